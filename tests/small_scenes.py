"""Small scenes the CPU tests share."""


def tiny_hydrostatic(**over):
    """~1000 fluid particles: a 0.5 m column at spacing 0.05 in a 0.5 × 1 × 0.5 m box."""
    scene = {"kind": "hydrostatic", "box": [0.5, 1.0, 0.5], "fluid_height": 0.5, "spacing": 0.05}
    scene.update(over)
    return scene
