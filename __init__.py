"""flightnav: a pilot-in-the-loop flight simulator for inertial-navigation work.

The installed package is one import name, ``flightnav``, with the subpackages
``flightnav.nav`` (navigation math, SINS, sensor models, filters), ``flightnav.flightmodel``
(JSBSim, pilots, IMU synthesis), ``flightnav.app`` (the ``flightnav`` command) and
``flightnav.assets`` (scenarios and presets). The notebook API is documented in docs/api.md.
"""
