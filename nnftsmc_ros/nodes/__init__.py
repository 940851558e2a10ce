"""ROS 2 nodes of nnftsmc_ros: thin layers over the core."""
