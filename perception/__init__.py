"""Pure perception, geometry and the part (CAD) model: numpy arrays and plain parameters in,
dataclasses out. Imports none of ``executive``, ``behaviours`` or ``devices``."""
