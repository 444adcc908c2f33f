"""mirrorstereo.sim"""
