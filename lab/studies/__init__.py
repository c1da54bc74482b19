"""The studies: one question each, run as ``python -m lab.studies.<name>``."""
