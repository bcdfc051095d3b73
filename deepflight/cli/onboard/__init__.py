"""The commands that fly on the aircraft: ``deepflight fly`` and ``deepflight onboard-check``.

They ship to the Jetson (Python 3.6) and import only ``common``, ``link`` and ``onboard``.
"""
