"""Population studies: the virtual population, the sweep over gain sets, its runner and its report (docs/studies.md)."""
