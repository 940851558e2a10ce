"""The user's verbs of nnftsmc_ros (`nnftsmc <verb>`); what starts processes is in `harness`."""
