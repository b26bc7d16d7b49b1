"""ROS 2 through Zenoh (``swarm-bridge ros2``, MCAP files): the swarm in rmw_zenoh's wire format.

Roles: ``wire`` (keys, graph tokens, attachment, RIHS01 hashes, CDR with counted drops: pure),
``convert`` (swarm data <-> ROS 2 messages: pure), ``drive`` (an agent's command -> a robot's
ROS 2 command through bridges/safety.py: pure), ``config`` (the strict TOML), ``bridge`` (the
Zenoh runner), ``cli`` (the subcommand), ``mcap_out`` (ROS 2 MCAP files). docs/ros2.md.
"""
