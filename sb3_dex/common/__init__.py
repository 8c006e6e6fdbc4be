"""Machinery that several algorithms of the package share."""
