"""Navigation: geodesy and frame conventions, odometry, fusion, waypoint control. Pure."""
