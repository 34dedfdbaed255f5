"""Pure per-sample metric functions (VT-Micro energy/emissions, TTCI, speed SD)."""
