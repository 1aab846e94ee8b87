"""The network-emulation role: the pure link model every inter-agent message passes, and its shell."""
