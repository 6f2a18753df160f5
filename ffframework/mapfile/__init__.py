"""The saved-map format (``map.pt``): its version, checks, save and load.

:mod:`.format` writes and reads the payload safely (a map is data: registry names and
checked fields, never code; SHA-256 of the payload); :mod:`.saved` turns a loaded map
back into modules (:class:`~ffframework.mapfile.saved.SavedMap`); :mod:`.system` saves
and resumes a running system.
"""
