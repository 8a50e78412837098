"""The integrated system: pipeline stages, the closed-loop dodgeball experiment, replay, live run.

* :mod:`~go2_safety.experiment.pipeline`: perception -> Poisson h -> planner, one ``step()`` per stage.
* :mod:`~go2_safety.experiment.nodes`: the same stages as Zenoh nodes.
* :mod:`~go2_safety.experiment.dodgeball` / :mod:`~go2_safety.experiment.campaign`: the paper's
  Sec. V experiment on the simulated Go2, judged by ground truth (:mod:`~go2_safety.experiment.outcome`).
* :mod:`~go2_safety.experiment.replay`, :mod:`~go2_safety.experiment.live`, :mod:`~go2_safety.experiment.bench`.

Importing this package starts nothing.
"""
