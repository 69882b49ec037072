"""How often the dashboard's frame thread updates each part of the pages [Hz].

Its own module so that the command line can state the defaults without importing viser.
"""

FRAME_HZ = 30.0
"""The frame thread's rate: the highest rate anything in the pages is updated at (the 3D scene, by default)."""

REFRESH_HZ = {"trace": 10.0, "status": 5.0, "text": 5.0, "plots": 5.0, "tabs": 1.0}
"""How often the frame thread refreshes each part [Hz]: the foot's trace in the scene, the loop status,
the banner and estimates text, the plots, and the tabs (metrics, gait plot, presets, hardware, studies).
Text is slow to lay out in a browser: more than a few updates a second only costs the page."""
