"""Reading and writing grey-value images (8/16-bit PNG and TIFF)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .atomic import atomic_output


class ImageReadError(OSError):
    """An image file is missing, unreadable or not a grey-value image."""


def read_image(path) -> np.ndarray:
    """Read a grey-value image as stored (uint8 or uint16), shape (rows, columns).

    Colour images are converted to grey. TIFF files go through tifffile.

    Parameters
    ----------
    path : str or Path
        The image file.

    Returns
    -------
    ndarray, shape (rows, columns)
        uint8 or uint16 grey values.

    Raises
    ------
    ImageReadError
        Naming the file, when it does not exist or cannot be decoded.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageReadError(f"{path}: no such image file")
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            image = tifffile.imread(path)
        except Exception as error:  # tifffile raises several types on corrupt data
            raise ImageReadError(f"{path}: cannot decode TIFF ({error})") from None
    else:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ImageReadError(f"{path}: cannot decode image (corrupt or unknown format)")
    if image.ndim == 3:
        if image.shape[2] == 4:
            image = image[:, :, :3]
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.shape[2] == 3 else image[..., 0]
    if image.ndim != 2:
        raise ImageReadError(f"{path}: expected a 2-D grey image, got shape {image.shape}")
    if image.dtype not in (np.uint8, np.uint16):
        raise ImageReadError(f"{path}: expected 8- or 16-bit pixels, got {image.dtype}")
    return image


def write_image(path, image: np.ndarray) -> None:
    """Write a uint8 or uint16 grey image atomically (PNG or TIFF by the suffix).

    The file is written to a temporary name in the same folder and renamed, so a failure
    never leaves a partial image behind.

    Parameters
    ----------
    path : str or Path
        The file to write; ``.tif``/``.tiff`` through tifffile, any other suffix through
        OpenCV.
    image : ndarray, shape (rows, columns)
        uint8 or uint16 grey values.

    Raises
    ------
    ValueError
        When ``image`` is not a 2-D uint8 or uint16 array.
    OSError
        When the folder of ``path`` does not exist or OpenCV cannot encode the image.
    """
    path = Path(path)
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{path}: can only write 2-D uint8/uint16 images, "
                         f"got {image.dtype} {image.shape}")
    suffix = path.suffix.lower()
    with atomic_output(path) as tmp:
        if suffix in (".tif", ".tiff"):
            import tifffile

            tifffile.imwrite(tmp, image)
        elif not cv2.imwrite(str(tmp), image):
            raise OSError(f"{path}: OpenCV could not encode the image")
