"""Test networks with drawn weights (an untrained RefineNet returns its input: a zero head hides errors)."""

from mirrorstereo.refine import RefineNet


def randomize(net: RefineNet, std: float) -> RefineNet:
    """Every weight of ``net`` drawn from N(0, std^2) (torch's global generator: seed it first), eval mode."""
    for p in net.parameters():
        p.data.normal_(0, std)
    return net.eval()
