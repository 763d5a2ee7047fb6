"""Evaluation suites (bpy-free): what the numbers in docs/EVALUATION.md are computed by."""
