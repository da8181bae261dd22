"""A real depth camera as a FrameSource, through OpenCV's OpenNI2 backend.

pip's opencv-python-headless is built without OpenNI2; a cell PC with a Kinect/Xtion-class
camera needs an OpenCV built with it (``cv2.getBuildInformation()`` lists "OpenNI2: YES").
Without it, or without a camera, opening fails with a one-line :class:`CameraError`.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from agent.config import CameraConfig
from agent.geometry import Camera
from agent.records import DepthFrame, SourceItem


class CameraError(RuntimeError):
    pass


class DepthCamera:
    def __init__(self, config: CameraConfig, device: int = 0):
        cap = cv2.VideoCapture(cv2.CAP_OPENNI2 + int(device))
        if not cap.isOpened():
            raise CameraError(f"no OpenNI2 depth camera at index {device} (or this OpenCV lacks OpenNI2); use --recording")
        self._cap = cap
        self.camera_config = config
        self.camera = Camera.from_config(config)
        self.meta = {"source": "openni2", "device": device}
        self.n_read = 0

    def __iter__(self):
        while True:
            if not self._cap.grab():
                raise CameraError("the camera stopped delivering frames")
            ok, depth = self._cap.retrieve(None, cv2.CAP_OPENNI_DEPTH_MAP)
            t = time.monotonic()
            if not ok or depth is None:
                raise CameraError("the camera delivered no depth map")
            depth = np.asarray(depth, dtype=np.uint16)
            if depth.shape != (self.camera.height, self.camera.width):
                depth = cv2.resize(depth, (self.camera.width, self.camera.height), interpolation=cv2.INTER_NEAREST)
            self.n_read += 1
            yield SourceItem(DepthFrame(self.n_read, t, depth))
