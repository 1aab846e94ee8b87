"""Leaderless average consensus of single integrators, for the literature's rules that assume them
(Dimarogonas, Frazzoli and Johansson 2012). It reuses the consensus package's follower bank and rules."""
from etswarm.models.average.model import AverageConsensus

__all__ = ["AverageConsensus"]
