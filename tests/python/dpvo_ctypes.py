"""dpvo through ctypes: python3 dpvo_ctypes.py LIBDPVO FLASH OUT FRAME...

Runs a flash image over frames given as binary netpbm files (P6 RGB or P5
gray, 8-bit; any decoder will do, this keeps the example free of
dependencies) and writes OUT/poses.txt and OUT/depth/%06d.png, the bytes
`dpvo run` writes for the same frames.
"""
import ctypes as C
import os
import sys


class Pose(C.Structure):
    _fields_ = [("frame", C.c_uint32), ("estimated", C.c_bool), ("camera_to_world", C.c_double * 12)]


def netpbm(path):
    """(pixels, width, height, format): DPVO_PIXEL_RGB8 = 0, DPVO_PIXEL_GRAY8 = 1."""
    data = open(path, "rb").read()
    magic, w, h, maxval, pixels = data.split(maxsplit=4)
    assert magic in (b"P6", b"P5") and maxval == b"255", f"{path}: not an 8-bit P6/P5 file"
    return pixels, int(w), int(h), 0 if magic == b"P6" else 1


def main(lib_path, flash, out, *frames):
    lib = C.CDLL(lib_path)
    lib.dpvo_status_message.restype = C.c_char_p

    def check(status):
        if status != 0:
            raise RuntimeError(lib.dpvo_status_message(status).decode())

    image = open(flash, "rb").read()
    _, cw, ch, _ = netpbm(frames[0])
    size = C.c_size_t()
    check(lib.dpvo_arena_size(image, C.c_size_t(len(image)), cw, ch, C.byref(size)))
    align = 16  # DPVO_ARENA_ALIGN
    raw = (C.c_uint8 * (size.value + align))()
    arena = C.addressof(raw) + (-C.addressof(raw)) % align
    pipeline = C.c_void_p()
    check(lib.dpvo_open(image, C.c_size_t(len(image)), cw, ch, C.c_void_p(arena), size, C.byref(pipeline)))
    png_size = C.c_size_t()
    check(lib.dpvo_depth_png_size(pipeline, C.byref(png_size)))
    png, written = (C.c_uint8 * png_size.value)(), C.c_size_t()
    line = C.create_string_buffer(256)  # DPVO_KITTI_LINE_MAX
    os.makedirs(os.path.join(out, "depth"), exist_ok=True)
    poses = []

    def drain():
        pose, has = Pose(), C.c_bool()
        while True:
            check(lib.dpvo_next_pose(pipeline, C.byref(pose), C.byref(has)))
            if not has.value:
                return
            check(lib.dpvo_pose_kitti_line(C.byref(pose), line, C.c_size_t(256), C.byref(written)))
            poses.append(line.value.decode() + "\n")

    for k, path in enumerate(frames):
        pixels, w, h, fmt = netpbm(path)
        check(lib.dpvo_push_frame(pipeline, pixels, C.c_size_t(len(pixels)), w, h, fmt))
        check(lib.dpvo_depth_png(pipeline, png, png_size, C.byref(written)))
        with open(os.path.join(out, "depth", f"{k:06d}.png"), "wb") as f:
            f.write(bytes(png)[: written.value])
        drain()
    check(lib.dpvo_finish(pipeline))
    drain()
    lib.dpvo_close(pipeline)
    with open(os.path.join(out, "poses.txt"), "w") as f:
        f.write("".join(poses))


if __name__ == "__main__":
    main(*sys.argv[1:])
