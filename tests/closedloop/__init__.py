"""Tests of vdrive_eval.closedloop (Bench2Drive closed-loop metrics)."""
