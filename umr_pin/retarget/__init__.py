"""Stage II building blocks: bound points, residual and constraint blocks, the QP, filter and DP."""
