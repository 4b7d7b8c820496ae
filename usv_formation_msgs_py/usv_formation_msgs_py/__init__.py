"""usv_formation_msgs_py."""
