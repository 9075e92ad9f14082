"""Shipped human gait data (a package so that setuptools ships its json/md files)."""
