"""Inverse design (paper S4): objectives, the greedy best-first search and better searches."""
