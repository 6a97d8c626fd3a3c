"""Live views and recordings of the robot: a Foxglove bridge, MCAP recordings, a browser dashboard.

- :mod:`.scene`: the blocks on the floor from a telemetry frame (the kinematic core's poses), the path;
- :mod:`.commands`: commands from a view, run through ``Robot`` with its checks;
- :mod:`.topics`: telemetry and events as Foxglove topics (one mapping for live and recorded);
- :mod:`.bridge`: ``htetro bridge``, a Foxglove WebSocket server;
- :mod:`.record`: ``htetro monitor --mcap`` and ``htetro demo --mcap``;
- :mod:`.dash`: ``htetro dash``, a page served by the standard library (needs nothing installed).

The Foxglove parts need the ``viz`` extra (``pip install 'htetro[viz]'``); the dashboard does not.
"""
