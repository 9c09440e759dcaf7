"""Evaluation: dataset readers, disparity and image metrics, protocols, view-synthesis scoring.

Entry points: :func:`.disparity_eval.evaluate_disparity`, :func:`.view_eval.evaluate_views`,
:func:`.speed.benchmark_backend`; the CLI front end is ``stereo2view eval``.
"""
