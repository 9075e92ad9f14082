"""Shipped template library (a package so that setuptools ships its npz/md files)."""
