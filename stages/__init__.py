"""Thin DVC stage entry points: ``python -m stages.<name>`` reads its params section and calls ``pipeline``."""
