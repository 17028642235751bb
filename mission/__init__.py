"""pnd_fly.mission: mission files, the MAVSDK executor, the flight log and the post-flight report."""
