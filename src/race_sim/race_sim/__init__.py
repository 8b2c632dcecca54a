"""race_sim."""
