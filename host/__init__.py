"""The host: trajectories, controllers, the CAN client and the ``canarm`` CLI.

Data flows one way: trajectory -> controller -> CAN client -> CLI. The pure layers
(:mod:`host.arm.model`, :mod:`host.arm.trajectories`, :mod:`host.controllers`,
:mod:`host.run.metrics`) import neither python-can nor click. The host knows the drives only
through the frames of ``dbc/canarm.dbc``.
"""
