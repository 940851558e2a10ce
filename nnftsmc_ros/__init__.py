"""nnftsmc_ros: DDPG-NNFTSMC learned sliding mode control of a two-link arm on ROS 2."""
