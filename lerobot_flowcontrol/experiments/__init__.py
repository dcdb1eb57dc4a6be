"""Closed-loop experiments in the simulation (the harness behind the paper's figures)."""
