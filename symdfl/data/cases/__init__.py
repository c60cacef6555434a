"""The built-in case files (package data)."""
