"""The shipped data files (URDF, drive EDS, boards, demo scenario) as package data.

Found through :func:`guidance.paths.config_path`; nothing here is imported for its code.
"""
