"""Reading and writing grey-value images (8/16-bit PNG and TIFF)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .atomic import atomic_output

# Formats that keep 16-bit grey values (OpenCV writes others with 8).
SIXTEEN_BIT_SUFFIXES = (".png", ".tif", ".tiff", ".pgm")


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
        Naming the file, when it does not exist, cannot be decoded, holds several images
        (a multi-page TIFF) or is not of 8- or 16-bit pixels.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageReadError(f"{path}: no such image file")
    tiff = path.suffix.lower() in (".tif", ".tiff")
    if tiff:
        import tifffile

        try:
            image = tifffile.imread(path)
        except Exception as error:  # tifffile raises several types on corrupt data
            raise ImageReadError(f"{path}: cannot decode TIFF ({error})") from None
    else:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ImageReadError(f"{path}: cannot decode image (corrupt or unknown format)")
    if image.ndim == 3 and image.shape[2] in (1, 2):  # grey, grey and alpha
        image = image[..., 0]
    elif image.ndim == 3 and image.shape[2] in (3, 4):  # colour, and alpha: dropped
        # tifffile gives the channels as stored (RGB), OpenCV as BGR.
        image = cv2.cvtColor(np.ascontiguousarray(image[..., :3]),
                             cv2.COLOR_RGB2GRAY if tiff else cv2.COLOR_BGR2GRAY)
    elif image.ndim == 3:
        raise ImageReadError(f"{path}: {image.shape[0]} images or planes of "
                             f"{image.shape[2]} x {image.shape[1]} pixels in one file; "
                             "expected one grey image")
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
        When ``image`` is not a 2-D uint8 or uint16 array, OpenCV has no format for the
        suffix, or a uint16 image would lose its 8 high bits in it (anything but
        :data:`SIXTEEN_BIT_SUFFIXES`).
    OSError
        When the folder of ``path`` does not exist or OpenCV cannot encode the image.
    """
    path = Path(path)
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{path}: can only write 2-D uint8/uint16 images, "
                         f"got {image.dtype} {image.shape}")
    suffix = path.suffix.lower()
    tiff = suffix in (".tif", ".tiff")
    if not tiff and not cv2.haveImageWriter(str(path)):
        raise ValueError(f"{path}: no image format for the suffix {suffix!r} "
                         "(.png or .tif keep 16 bits)")
    if image.dtype == np.uint16 and suffix not in SIXTEEN_BIT_SUFFIXES:
        # OpenCV would write 8 bits of it, with a warning on the console only.
        raise ValueError(f"{path}: a {suffix} file holds 8 bits; write 16-bit images as "
                         ".png or .tif")
    with atomic_output(path) as tmp:
        if tiff:
            import tifffile

            tifffile.imwrite(tmp, image)
        else:
            try:
                written = cv2.imwrite(str(tmp), image)
            except cv2.error as error:  # e.g. 16 bits into a format of 8
                raise OSError(f"{path}: OpenCV could not encode the image "
                              f"({str(error).strip().splitlines()[-1]})") from None
            if not written:
                raise OSError(f"{path}: OpenCV could not encode the image")
