"""platoonctl: hybrid platooning of connected, autonomous and human-driven vehicles on SUMO."""

__version__ = "0.1.0"
