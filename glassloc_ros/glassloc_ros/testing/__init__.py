"""Test support: a harness that runs nodes as separate processes on a private DDS domain."""
