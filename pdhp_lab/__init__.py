"""pdhp-lab: an interactive lab for potential-field dual heuristic programming.

Core (numpy only): ``model`` (eqs. 1-7), ``paths`` (leader, eq. 2),
``fields`` (eqs. 11, 36, 37), ``config`` (frozen dataclasses), ``learner``
(Section 3, Algorithm 1), ``evaluate`` (one simulator and metrics).
Around it: ``scenario_io`` (YAML), ``weights`` (JSON), ``cli``, ``app`` (viser).
"""
__version__ = "0.1.0"
