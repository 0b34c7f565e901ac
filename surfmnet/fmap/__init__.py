"""Functional-map layer: projection and closed-form solve, the structural penalties E1..E4, p2p <->
functional-map conversions, ICP and ZoomOut.
"""
