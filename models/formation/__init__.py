"""Formation control with connectivity maintenance under intermittent sensing, chapter 3.

model.py the model, agents.py the stop-go agents, navigation.py the navigation function, plant.py the
kinematic plant with its checks, figures.py and scene.py what a report and a recording show."""
from etswarm.models.formation.model import FormationStopGo

__all__ = ["FormationStopGo"]
