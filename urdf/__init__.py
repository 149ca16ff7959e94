"""Data only: the bundled Schunk PRL arm + Schunk Dexterous Hand URDF (``schunk_sdh.urdf``).

A package so that the URDF is found as package data (``importlib.resources``), independent of
the working directory.
"""
