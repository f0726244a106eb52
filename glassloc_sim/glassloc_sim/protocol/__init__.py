"""The grasp-success protocol (the paper's Tables I and II) over the simulated node graph.

- :mod:`.graph`: the simulated graph of ``config/launch/sim_graph.yaml`` started as processes;
- :mod:`.scenes`: a scene set up again with a small seeded perturbation;
- :mod:`.table`: the simulator's state read as outcomes (on the tray, knocked over, fallen);
- :mod:`.grasps`: the oracle and floor grasp sources (ground-truth grasps, random grasps);
- :mod:`.runner`: one run of one scene in one perception mode, trial by trial.

``glassloc-bench protocol`` (:mod:`glassloc_sim.benchmarks.protocol`) runs it over scenes, runs and modes.
"""
