"""
The harness: what starts, isolates and watches the package's processes (no user verb here).

``launch`` (the one launcher: node commands, environments, params files, record gates),
``procs`` (process groups), ``ros_runner`` (one scenario through the ROS graph), ``monitor``
(episode errors, latched topics, ``~/reset``), ``netns`` (test hosts in network namespaces),
``discovery_server`` (the fleet's Fast DDS discovery server), ``fault_campaign`` (SIGINT /
SIGKILL at random moments) and ``poison_probe`` (issue 24's hostile peer). The user's verbs
live in :mod:`nnftsmc_ros.tools` and call these.
"""
