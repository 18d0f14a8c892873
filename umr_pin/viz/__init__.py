"""Headless pictures: robot renders, contact sheets and GIFs (Pillow), metric plots (matplotlib Agg); the web viewer."""
