"""usv_formation_control."""
