"""Live: FAP frames solved as they arrive and sent to browser viewers (``fapplay serve``).

- :mod:`.solving`: one frame at a time through the player's solver, warm-started, into the message viewers get
  (an avatar bank's: its own targets and bones; ARKit-52 weights for viewers that ask);
- :mod:`.pacing`: frames released at their stream times (a burst plays at its frame rate, a real-time
  sender passes straight through), with a bounded queue that pushes back on a sender that runs ahead;
- :mod:`.record`: what was played, as a regular-rate ``.fap`` (and a video or glTF rendered from it);
- :mod:`.server`: the HTTP and WebSocket server (aiohttp): the viewer page, the bank as ``.glb``, ``/ws``
  for viewers, ``/ingest`` for senders, ``/stats``; tokens, limits, slow viewers;
- :mod:`.sources`: the SOURCE argument: a ``.fap`` file (played at its fps, ``--loop``), ``-`` (stdin),
  ``tcp:PORT`` (text frames over a plain socket) or ``stomp://HOST:PORT/topic/NAME`` (Greta's ActiveMQ topic);
- :mod:`.send`: frames sent live, the URL picking the transport: to a serve's ``/ingest`` or a Greta topic;
- :mod:`.greta`: Greta's FAP messages read and written, its 25 fps clock; :mod:`.stomp`: the STOMP connection
  (stomp.py, the ``[greta]`` extra), kept up across broker restarts, incoming frames bounded;
- ``web/``: the viewer (plain ES modules) and the three.js files it imports, vendored with their licence.

May import: :mod:`fapstream.errors`, ``util``, ``mpeg4``, ``face``, ``bank``, ``solvers``, ``gltf``,
``pipeline``, ``arkit``.
"""
