"""Postural synergies (thesis chapter 6): not yet implemented (issue 7)."""
