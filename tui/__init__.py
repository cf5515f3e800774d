"""Textual terminal dashboard (``mailbot dash``)."""
