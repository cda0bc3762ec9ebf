"""Team behaviour: mission, formation shapes and slots, radio, leader-follower, avoidance and
ray sensing. Imports only physics and the shared state types."""
