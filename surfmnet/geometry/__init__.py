"""Geometry layer: mesh I/O and validation, remeshing, Laplace-Beltrami eigenbasis, geodesics,
descriptors (SHOT, WKS, HKS), DiffusionNet's operators.
"""
