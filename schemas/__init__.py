"""Typed messages and the one table of topics."""
