"""Helpers shared by the tests (plain functions, no fixtures); imported as
``from helpers.<module> import ...`` -- see tests/conftest.py."""
