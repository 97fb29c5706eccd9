"""The ROS 2 simulator node and its parts.

- :mod:`.core`: the run without ROS (:class:`~.core.SimRun`: stepping rules, command policing,
  reply statistics).
- :mod:`.config`: the node's parameters (:data:`~.config.SIM_PARAMETERS`, :func:`~.config.sim_config`).
- :mod:`.start_gate`: when the run starts (every agent up and subscribed, the startup timeout).
- :mod:`.recorder`: what goes into the bag, and how.
- :mod:`.sim_node`: :class:`~.sim_node.SimNode`, which only wires these to topics and timers, and
  ``main()`` (``python -m furniture_sim.node.sim_node``, ``ros2 run furniture_sim sim_node``).

Importing this package imports no rclpy; :mod:`.recorder` and :mod:`.sim_node` do.
"""
