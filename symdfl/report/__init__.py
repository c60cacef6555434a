"""Outputs for people: tables, CSV, plots, and the main job that writes ``report.md``."""
