"""Developer tools for the NAO model and the reference gaits (run them from ``scripts/dev/`` and ``scripts/build/``)."""
