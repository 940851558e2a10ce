"""ROS 2 plumbing shared by the nodes and tools: graph names, QoS, messages, process runtime."""
