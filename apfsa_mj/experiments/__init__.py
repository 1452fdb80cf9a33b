"""Sweeps over scenes, planners, seeds and conditions: the benchmark and the robustness sweep."""
