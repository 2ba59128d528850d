"""osn: OpenStereoNet (Zhong, Li, Dai 2018), stereo that learns online from the video it watches."""
from .config import PRESETS, Config
from .network import OpenStereoNet
from .checkpoint import load_checkpoint, save_checkpoint
from .online import FrameResult, Session, run_online

__all__ = ["Config", "PRESETS", "OpenStereoNet", "Session", "FrameResult", "run_online", "save_checkpoint",
           "load_checkpoint"]
__version__ = "0.1.0"
