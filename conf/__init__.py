"""Hydra configs shipped with retarget_framework (importable so `pkg://retarget_conf` resolves)."""
