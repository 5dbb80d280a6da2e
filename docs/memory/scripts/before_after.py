import sys
from evobot_sim.paper2d.storage import ScalingConfig, fig_scaling
from evobot_sim.paper2d.gsom_rules import GSOMRulesConfig, fig_gsom_rules
out = sys.argv[1]
fig_scaling(ScalingConfig(n_tasks=6, steps=300, thresholds=(0.3, 0.7)), out + "/scaling", workers=2, progress=False)
TINY = GSOMRulesConfig(seeds=2, steps=600, bins_onehot=10, bins_tabular=6, long_seeds=1, long_tasks=4, long_steps=400, max_nodes=36)
fig_gsom_rules(TINY, out + "/rules", workers=2, progress=False)
print("ok")
