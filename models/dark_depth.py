#!/usr/bin/env python3
"""Where a sequence's dark pixels are in depth: the ambiguity a depth net
trained on both scenes has to resolve from context alone.

usage: python3 models/dark_depth.py SEQUENCE_DIR [SEQUENCE_DIR ...] [--dark 0.2]

SEQUENCE_DIR is a KITTI-layout sequence of `dpvo synth` (image_2/*.png, RGB
8-bit; depth/*.png, 16-bit, metres x 256, 0 = no value). A pixel is dark
when its luma, the mean of R, G and B over 0-1 (the rule of the
depth_bias_probe example), is below --dark. For each sequence it prints the
share of the valid pixels that are dark, how the dark pixels split over the
ground-truth depth bins of depth_breakdown (0-5, 5-10, 10-20, 20-40, 40-80 m,
beyond), and, per bin, the share of that bin's pixels that are dark.

Pure Python (zlib and struct): the PNG reader handles the non-interlaced 8-bit
RGB and 16-bit gray images that `dpvo synth` writes, and nothing else.
"""
import argparse
import os
import struct
import sys
import zlib

EDGES = [5.0, 10.0, 20.0, 40.0, 80.0]
LABELS = ["0-5", "5-10", "10-20", "20-40", "40-80", ">80"]


def read_png(path):
    """(width, height, channels, bytes per sample, unfiltered rows)."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        sys.exit(f"{path}: not a PNG file")
    pos, idat, header = 8, [], None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        pos += 12 + length
    width, height, depth, colour, _, _, interlace = header
    channels = {0: 1, 2: 3}.get(colour)
    if channels is None or depth not in (8, 16) or interlace:
        sys.exit(f"{path}: only non-interlaced 8/16-bit gray or RGB PNGs are read")
    bpp = channels * depth // 8
    stride = width * bpp
    raw = zlib.decompress(b"".join(idat))
    rows, prev = [], bytearray(stride)
    for y in range(height):
        kind = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if kind == 1:
                line[i] = (line[i] + a) & 0xFF
            elif kind == 2:
                line[i] = (line[i] + b) & 0xFF
            elif kind == 3:
                line[i] = (line[i] + (a + b) // 2) & 0xFF
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pred) & 0xFF
        rows.append(line)
        prev = line
    return width, height, channels, depth // 8, rows


def sequence_counts(seq, dark):
    """Per depth bin: [all valid pixels, dark pixels]."""
    counts = [[0, 0] for _ in LABELS]
    names = sorted(n for n in os.listdir(os.path.join(seq, "depth")) if n.endswith(".png"))
    if not names:
        sys.exit(f"{seq}/depth: no PNG files")
    for name in names:
        w, h, _, _, depth_rows = read_png(os.path.join(seq, "depth", name))
        wi, hi, ch, _, image_rows = read_png(os.path.join(seq, "image_2", name))
        if (w, h) != (wi, hi) or ch != 3:
            sys.exit(f"{seq}/image_2/{name}: expected RGB {w}x{h} beside its depth")
        for y in range(h):
            d_row, i_row = depth_rows[y], image_rows[y]
            for x in range(w):
                d = ((d_row[2 * x] << 8) | d_row[2 * x + 1]) / 256.0
                if d <= 0.0:
                    continue
                b = next((k for k, e in enumerate(EDGES) if d < e), len(EDGES))
                counts[b][0] += 1
                luma = (i_row[3 * x] + i_row[3 * x + 1] + i_row[3 * x + 2]) / 765.0
                if luma < dark:
                    counts[b][1] += 1
    return counts


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequences", nargs="+")
    ap.add_argument("--dark", type=float, default=0.2)
    args = ap.parse_args()
    print(f"dark: luma < {args.dark}; bins in metres of ground-truth depth")
    print("sequence  dark share | dark pixels by depth: " + " / ".join(LABELS) + " | dark share within each bin")
    for seq in args.sequences:
        counts = sequence_counts(seq, args.dark)
        total = sum(c[0] for c in counts)
        dark_total = sum(c[1] for c in counts)
        split = " / ".join(f"{c[1] / max(dark_total, 1):.2f}" for c in counts)
        within = " / ".join(f"{c[1] / c[0]:.2f}" if c[0] else "-" for c in counts)
        print(f"{seq}  {dark_total / max(total, 1):.2f} | {split} | {within}")


if __name__ == "__main__":
    main()
