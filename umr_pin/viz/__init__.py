"""Headless pictures (matplotlib Agg): robot renders, contact sheets, GIFs, metric plots; the web viewer."""
