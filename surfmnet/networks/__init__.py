"""Descriptor networks: the SURFMNet residual MLP.
"""
