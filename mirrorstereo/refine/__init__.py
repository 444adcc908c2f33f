"""mirrorstereo.refine"""
