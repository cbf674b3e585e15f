"""Evaluation of tracked poses against ground truth (thesis 4.6): joint errors, plots, tables."""
