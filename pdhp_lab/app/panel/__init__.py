"""The lab's control panel, one module per tab (``gui.LabGui`` composes them).

    base.py        widgets' plumbing: apply a change, report a refusal, set a value quietly
    run.py         the controls above the tabs and the Run tab (plots, replay, metrics, compare)
    scenario.py    the Scenario tab (presets, mouse mode, obstacles, path, robot)
    parameters.py  the Parameters tab (log-scale sliders with their number boxes)
    files.py       the Files tab (weights, scenario, snapshot; the upload limit)
    sweep.py       the Sweep tab (axes, heatmap filling in, cells to load, Table I)

A panel talks to the lab through its public methods only (``mark``, ``show_message``,
``snapshot`` and the commands); ``refresh`` runs on the view thread.
"""
