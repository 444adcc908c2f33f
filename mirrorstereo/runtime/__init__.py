"""mirrorstereo.runtime"""
