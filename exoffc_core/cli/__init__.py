"""The ``exoffc`` command line: simulate, presets, emulate, sweep (``serve`` is added by the dashboard, ``app``)."""
