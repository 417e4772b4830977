"""Layer 6: how good a robot motion is — the paper's metrics, ``br_sdk.evaluate``, MuJoCo playback, the demo."""
