"""The runtime every role runs on: a Bus (Zenoh or in-process), a Clock, and the sample protocol."""
