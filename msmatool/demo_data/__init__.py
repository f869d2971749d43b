"""Synthetic demo logs (installed as msmatool.demo_data); see README.md beside this file."""
