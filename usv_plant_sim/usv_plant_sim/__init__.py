"""usv_plant_sim."""
