"""Scoring a processed run against a simulator's truth: a step apart from the product."""
