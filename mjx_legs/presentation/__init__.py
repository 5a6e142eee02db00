"""Presentation layer: figures, the report (``mjx-legs report``) and videos (``mjx-legs video``).
Imports the core, study and analysis layers only.
"""
