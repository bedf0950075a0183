"""The station's LCM message types: ``palpation.lcm`` and the Python bindings
``lcm-gen`` made of it (``palpation/``, not to be edited by hand; see
``systems.lcm_messages`` for the channels and the conversions)."""
