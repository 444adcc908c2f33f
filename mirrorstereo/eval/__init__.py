"""mirrorstereo.eval"""
