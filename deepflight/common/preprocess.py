"""The one conversion from a camera image to what the policy sees (SPEC §1).

The simulator's observation stack and the onboard runner both call
:func:`to_policy_frame`, so the policy sees the same pixels in training, in SITL and on
the aircraft. Python 3.6 compatible; imports numpy and OpenCV only.
"""
import cv2
import numpy as np

from deepflight.common.observation import FRAME_SIZE


def to_policy_frame(image, size=FRAME_SIZE):
    """Return ``image`` as a ``uint8 (size, size)`` grayscale frame.

    ``image`` is ``uint8`` RGB ``(H, W, 3)``, RGBA ``(H, W, 4)`` or already gray ``(H, W)``.
    A 4:3 image is squashed into the square, as the paper's resize did. Resizing uses
    ``cv2.INTER_AREA``; an image already ``size x size`` is not resampled at all.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError("camera image must be uint8, got %s" % image.dtype)
    if image.ndim >= 2 and (image.shape[0] < 1 or image.shape[1] < 1):
        raise ValueError("camera image is empty: shape %s" % (image.shape,))
    if image.ndim == 3 and image.shape[2] == 4:
        gray = cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY)
    elif image.ndim == 3 and image.shape[2] == 3:
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    elif image.ndim == 2:
        gray = image
    else:
        raise ValueError("camera image must be (H, W), (H, W, 3) or (H, W, 4), got shape %s"
                         % (image.shape,))
    if gray.shape != (size, size):
        gray = cv2.resize(gray, (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(gray)
