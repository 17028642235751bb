"""pnd_fly.sim"""
