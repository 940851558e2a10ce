"""Command-line tools of nnftsmc_ros: benchmark, training, bringup, echo, plot, demo."""
