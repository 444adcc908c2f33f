"""mirrorstereo.recon"""
