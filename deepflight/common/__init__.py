"""Pieces every layer shares: frame preprocessing, clocks, frame types.

Everything in this package must import on Python 3.6 (JetPack 4.6) with only numpy and
OpenCV installed: no dataclasses, no ``from __future__ import annotations``, no pybullet,
gymnasium or torch.
"""
