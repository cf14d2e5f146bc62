"""The browser lab: one viser session per browser tab (see :mod:`app.lab.server`).

``session``  LabSession: the state of one tab and the thread that steps its Simulation(s)
``gui``      control panels generated from a controller's parameter schema
``plots``    rolling uPlot charts of V(t), the tracking error, torques and the law's signals
``scene3d``  the arm in 3-D (Pinocchio's visual model), ghost, trail and payload
``share``    share codes and links that reopen a lab state
``wsclient`` a small client of viser's websocket protocol (tests and the benchmark)
"""
