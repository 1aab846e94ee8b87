"""The switched two-link arm under output feedback, chapter 2, as a networked loop.

model.py the model, control.py the controller and filter, plant.py the arm's dynamics, design.py the
gains and the dwell-time bound, figures.py what a report shows."""
from etswarm.models.arm.model import ArmSwitched

__all__ = ["ArmSwitched"]
