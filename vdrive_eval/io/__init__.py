"""Readers and writers: JSON files, predictions, ground truth, nuScenes tables, foreign formats."""
