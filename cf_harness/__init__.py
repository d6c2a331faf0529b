"""The harness: wires a SUMO ``World`` to controllers (the in-process experiment, the
Gymnasium env, rollouts, training runs) and reports on the runs. Above ``sumo_bridge`` and
``policies``, below the ROS nodes and the scripts; imports no ROS."""
