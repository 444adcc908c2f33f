"""mirrorstereo.segment"""
