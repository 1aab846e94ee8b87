"""The follower agent role: its pure core (estimates, triggers, controller) and its process shell."""
