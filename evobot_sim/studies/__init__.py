"""The robot studies of Section 4.2 on the EvoBot bench, and the checks that say whether they can mean anything.

``robot_study``
    the transfer study: exploration, source tasks, knowledge base, targets
    (:func:`~evobot_sim.studies.robot_study.run_robot_study`, :class:`~evobot_sim.studies.robot_study.RobotStudyConfig`).
``study_jobs``, ``study_checks``
    its knowledge files and target jobs; its checks, as jobs.
``report``
    its report, one entry point: the checks' reports, figures, CSVs, verdicts, the replay, the summary.
``arena_check``
    the share of free poses that count as "close" to an obstacle.
``source_check``
    do the stored source policies beat random weights?
``study_folder``
    a finished study's folder read back (its explored source weights).
``ablation``
    the representation × arena × budget grid of the robot study.
"""
