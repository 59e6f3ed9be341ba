#!/usr/bin/env python3
"""Makes data/dicom-compressed/: a 64x64 crop of the four phantom slices in data/dicom-head-phantom
(BSD-2-Clause, see its NOTICE.md), stored uncompressed (native/) and compressed by GDCM with RLE
lossless, JPEG lossless (process 14, first-order prediction), JPEG 2000 lossless, and, from an
8-bit windowed copy (native8/), JPEG baseline; and JPEG-LS, which vicinity refuses by name (its
decoder, CharLS, is C). Needs pydicom, numpy and python-gdcm.

    make_compressed.py data/dicom-head-phantom data/dicom-compressed
"""

import os
import sys

import gdcm
import numpy as np
import pydicom

SRC, DST = sys.argv[1:3]
SLICES = ["I470", "I480", "I490", "I500"]
R0, C0, N = 224, 224, 64  # the crop: rows and columns R0..R0+N, C0..C0+N


def crop(ds):
    rows, cols = ds.PixelSpacing  # between rows, between columns
    iop = [float(x) for x in ds.ImageOrientationPatient]
    ipp = np.array([float(x) for x in ds.ImagePositionPatient])
    along_row, along_col = np.array(iop[:3]), np.array(iop[3:])
    ipp = ipp + C0 * float(cols) * along_row + R0 * float(rows) * along_col
    ds.ImagePositionPatient = [f"{x:.6f}" for x in ipp]
    ds.PixelData = ds.pixel_array[R0:R0 + N, C0:C0 + N].copy().tobytes()
    ds.Rows = ds.Columns = N
    return ds


def to_8_bit(ds):
    hu = ds.pixel_array.astype(np.float64) * float(ds.RescaleSlope) + float(ds.RescaleIntercept)
    grey = np.clip((hu + 200) / 1200 * 255, 0, 255).astype(np.uint8)
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 8, 8, 7, 0
    ds.RescaleSlope, ds.RescaleIntercept = 1, 0
    ds.PixelData = grey.tobytes()
    return ds


def transcode(src, dst, syntax):
    reader = gdcm.ImageReader()
    reader.SetFileName(src)
    assert reader.Read(), src
    change = gdcm.ImageChangeTransferSyntax()
    change.SetTransferSyntax(gdcm.TransferSyntax(syntax))
    change.SetInput(reader.GetImage())
    assert change.Change(), (src, syntax)
    writer = gdcm.ImageWriter()
    writer.SetFileName(dst)
    writer.SetFile(reader.GetFile())
    writer.SetImage(change.GetOutput())
    assert writer.Write(), dst


def main():
    for d in ["native", "native8", "rle", "jpeg-lossless", "jpeg2000", "jpeg-baseline", "jpeg-ls"]:
        os.makedirs(os.path.join(DST, d), exist_ok=True)
    for name in SLICES:
        ds = crop(pydicom.dcmread(os.path.join(SRC, name)))
        native = os.path.join(DST, "native", name)
        ds.save_as(native)
        native8 = os.path.join(DST, "native8", name)
        to_8_bit(pydicom.dcmread(native)).save_as(native8)
        T = gdcm.TransferSyntax
        transcode(native, os.path.join(DST, "rle", name), T.RLELossless)
        transcode(native, os.path.join(DST, "jpeg-lossless", name), T.JPEGLosslessProcess14_1)
        transcode(native, os.path.join(DST, "jpeg2000", name), T.JPEG2000Lossless)
        transcode(native8, os.path.join(DST, "jpeg-baseline", name), T.JPEGBaselineProcess1)
        transcode(native, os.path.join(DST, "jpeg-ls", name), T.JPEGLSLossless)


if __name__ == "__main__":
    main()
