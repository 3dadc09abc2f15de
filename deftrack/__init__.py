"""deftrack: find where a soft object has deformed in RGB-D frames and guide a robot there.

Frame convention used everywhere: ``T_<to>_<from>`` maps points from frame ``<from>`` into frame
``<to>``: ``p_base = T_base_camera @ p_camera``; compositions cancel inner names,
``T_base_camera = T_base_flange @ T_flange_camera``. Lengths are metres, angles radians, unless a name
says otherwise (``_px``, ``_mm``, ``_deg``).
"""

__version__ = "0.1.0"
