"""ARC protocol package: MAVLink dialect, links, parameters, commands and the lean HIL codec.

Modules (import what you need; nothing heavy is loaded here):

- ``protocol.dialect``: ``mavlink`` (the generated ARC dialect module), ``new_mav``, ``use_in_mavutil``
- ``protocol.hil_codec``: struct codec for HIL_SENSOR / HIL_ACTUATOR_CONTROLS, ``FrameReader``
- ``protocol.links``: ``open_link`` for udpin/udpout/tcp/tcpin/serial connection strings
- ``protocol.tlog``: ``TlogWriter`` (MAVProxy's .tlog format)
- ``protocol.params``: the ARC parameter table and ``validate``
- ``protocol.param_server`` / ``protocol.param_client``: both ends of the parameter protocol
- ``protocol.commands``: ``CommandServer`` and ``send_command``
"""
