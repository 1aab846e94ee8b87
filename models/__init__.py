"""Models etswarm ships; each is a plug-in like a user's (contracts/model.py, docs/models.md)."""
