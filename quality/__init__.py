"""Grasp quality measures (thesis 3.1.5, 3.1.6, 3.2): not yet implemented (issue 5)."""
