"""pnd_fly.planner"""
