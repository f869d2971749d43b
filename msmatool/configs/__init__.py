"""Shipped configurations (installed as msmatool.configs)."""
