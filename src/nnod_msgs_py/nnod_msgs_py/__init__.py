"""nnod_msgs_py."""
