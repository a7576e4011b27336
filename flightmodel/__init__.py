"""flightmodel: JSBSim flight dynamics, pilot input sources and IMU truth synthesis.

Only this package imports ``jsbsim``; it speaks SI units and radians on its interface and
converts JSBSim's feet, degrees and NED/FRD frames once, here (see ``nav`` for the frame and
attitude conventions it follows). It never imports the navigation filters.
"""
