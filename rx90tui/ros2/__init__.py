"""The cell on ROS 2, over DDS (issue 19): Eclipse Cyclone DDS's Python binding, no ROS 2
installation needed (the extra ``rx90tui[ros2]``).

- :mod:`~rx90tui.ros2.settings`: the ``[ros2]`` table;
- :mod:`~rx90tui.ros2.messages`: the ROS 2 message types as DDS types, defined once;
- :mod:`~rx90tui.ros2.dds`: Cyclone DDS configured as a ROS 2 node (network, QoS, XCDR1);
- :mod:`~rx90tui.ros2.node`: the node of a daemon — joint states, frames, URDF, diagnostics;
- :mod:`~rx90tui.ros2.bridge`: the node's DDS participant, in a supervised child process;
- :mod:`~rx90tui.ros2.scene`: the scene's obstacles and the nearest pair as markers;
- :mod:`~rx90tui.ros2.commands`: master poses, MoveIt Servo commands, joint trajectories into
  the safety pipeline;
- :mod:`~rx90tui.ros2.rosbag`: a recorded session as a rosbag2 directory;
- :mod:`~rx90tui.ros2.sim`: ``rx90tui ros2-sim``, the other side for rehearsals and tests.

Only :mod:`~rx90tui.ros2.settings` is imported without the extra.
"""
