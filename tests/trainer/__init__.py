"""Tests of trainer/: BC, GAIL, the hybrid algorithms, configs, training runs."""
