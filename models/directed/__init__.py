"""Leaderless consensus of linear agents on a directed graph, with the trigger rules of Yang et al. 2016
and Li et al. 2021 as they print them (models/directed/model.py, models/directed/rules.py)."""
from etswarm.models.directed.model import DirectedConsensus

__all__ = ["DirectedConsensus"]
