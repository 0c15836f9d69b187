"""jspartan: real-time surgical workflow perception and confidence-aware control in JAX."""

__version__ = "0.1.0"
