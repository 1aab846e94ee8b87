"""Leader-follower consensus and containment of chapters 4 and 5: linear agents x' = A x + B u with
model-based estimates of their neighbours and event-triggered broadcasts.

model.py the model (its tables, parts and design), bank.py the followers of a host as one array bank,
triggers.py, literature_rules.py and bank_rules.py the trigger rules, design.py the gain design and the
certified threshold, checks.py the assumptions and the sampled loop, metrics.py the errors (4-4)/(5-3),
continuous_time.py the exact event instants of the continuous-time scheme."""
from etswarm.models.consensus.model import LinearConsensus

__all__ = ["LinearConsensus"]
