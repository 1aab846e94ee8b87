"""The plant-emulation role: true dynamics of every agent, leaders included, and its process shell."""
