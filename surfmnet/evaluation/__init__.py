"""Evaluation and reporting: geodesic errors, maps per method, tables beside the paper, studies,
pictures.
"""
