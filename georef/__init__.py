"""pnd_fly.georef"""
