"""Flight controllers, vectorised over the team."""
