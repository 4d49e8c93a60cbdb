"""Whole-block missions beyond the paper: a block's plan from its row layout (`plan`), pure
pursuit along a planned turn (`follow`), and the block flown in the simulator with the learned
policy in the lanes and the row's end seen by the camera (`block`)."""
