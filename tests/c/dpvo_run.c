/* dpvo_run FLASH DIR NN OUT: runs a flash image over the KITTI-layout
 * sequence DIR/sequences/NN (image_2/%06d.png, or image_0/ for gray) through
 * libdpvo and writes OUT/poses.txt and OUT/depth/%06d.png, the same bytes as
 * `dpvo run --flash FLASH --data DIR --sequence NN --out OUT`.
 *
 * Frames are decoded with libpng's simplified API (8-bit gray or RGB PNGs)
 * and pushed at camera size; the library resizes them as `dpvo run` does. A
 * frame that does not decode is pushed as a missing frame, as `dpvo run`
 * does; a sequence where none decodes is refused.
 * Every output file is written to a temporary name, synced, then renamed.
 * Exit status: 0 done, 2 bad input (named on stderr), 1 anything else. */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "dpvo.h"

static int fail(int code, const char *what, const char *why) {
    fprintf(stderr, "dpvo_run: %s: %s\n", what, why);
    return code;
}

/* The whole file at `path` in a malloc'd buffer (malloc's alignment suits the image). */
static unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    unsigned char *buf = NULL;
    if (fseek(f, 0, SEEK_END) == 0) {
        long n = ftell(f);
        if (n > 0 && fseek(f, 0, SEEK_SET) == 0 && (buf = malloc((size_t)n)) != NULL) {
            *len = fread(buf, 1, (size_t)n, f);
            if (*len != (size_t)n) { free(buf); buf = NULL; }
        }
    }
    fclose(f);
    return buf;
}

/* Writes `len` bytes to `path` through `path.tmp`, fsync and rename. */
static int write_atomic(const char *path, const void *data, size_t len) {
    char tmp[4096];
    if (snprintf(tmp, sizeof tmp, "%s.tmp", path) >= (int)sizeof tmp) return -1;
    FILE *f = fopen(tmp, "wb");
    if (!f) return -1;
    int ok = fwrite(data, 1, len, f) == len && fflush(f) == 0 && fsync(fileno(f)) == 0;
    ok = (fclose(f) == 0) && ok;
    if (!ok || rename(tmp, path) != 0) { remove(tmp); return -1; }
    return 0;
}

/* `dir/NNNNNN.png` (frame `k`) into `out`; 0 when the path does not fit. */
static int frame_path(char *out, size_t cap, const char *dir, int k) {
    int n = snprintf(out, cap, "%s/%06d.png", dir, k);
    return n > 0 && (size_t)n < cap;
}

/* One frame decoded to 8-bit RGB: pixels malloc'd, size in *w × *h. */
static unsigned char *decode_rgb(const char *path, uint32_t *w, uint32_t *h) {
    png_image img;
    memset(&img, 0, sizeof img);
    img.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_file(&img, path)) return NULL;
    img.format = PNG_FORMAT_RGB;
    unsigned char *px = malloc(PNG_IMAGE_SIZE(img));
    if (!px || !png_image_finish_read(&img, NULL, px, 0, NULL)) { free(px); png_image_free(&img); return NULL; }
    *w = img.width;
    *h = img.height;
    return px;
}

int main(int argc, char **argv) {
    if (argc != 5) return fail(2, "usage", "dpvo_run FLASH DIR NN OUT");
    const char *flash = argv[1], *data = argv[2], *seq = argv[3], *out = argv[4];
    char dir[4096], path[4096];
    struct stat st;
    if (snprintf(dir, sizeof dir, "%s/sequences/%s/image_2", data, seq) >= (int)sizeof dir - 16) return fail(2, data, "path too long");
    if (stat(dir, &st) != 0) snprintf(dir, sizeof dir, "%s/sequences/%s/image_0", data, seq);

    size_t image_len = 0;
    unsigned char *image = read_file(flash, &image_len);
    if (!image) return fail(2, flash, "cannot read");
    uint32_t cw = 0, ch = 0;
    unsigned char *first = NULL;
    for (int k = 0; !first && frame_path(path, sizeof path, dir, k) && stat(path, &st) == 0; k++)
        first = decode_rgb(path, &cw, &ch);
    if (!first) return fail(2, dir, "no frame decodes as an 8-bit PNG");
    free(first);

    size_t arena_len = 0;
    dpvo_status s = dpvo_arena_size(image, image_len, cw, ch, &arena_len);
    if (s != DPVO_STATUS_OK) return fail(2, flash, dpvo_status_message(s));
    void *arena = aligned_alloc(DPVO_ARENA_ALIGN, (arena_len + DPVO_ARENA_ALIGN - 1) / DPVO_ARENA_ALIGN * DPVO_ARENA_ALIGN);
    dpvo_pipeline *p = NULL;
    if (!arena) return fail(1, "arena", strerror(errno));
    s = dpvo_open(image, image_len, cw, ch, arena, arena_len, &p);
    if (s != DPVO_STATUS_OK) return fail(2, flash, dpvo_status_message(s));

    size_t png_cap = 0, png_len = 0, line_len = 0, poses_len = 0, poses_cap = 1 << 16;
    dpvo_depth_png_size(p, &png_cap);
    unsigned char *png = malloc(png_cap);
    char *poses = malloc(poses_cap);
    char depth_dir[4096];
    snprintf(depth_dir, sizeof depth_dir, "%s/depth", out);
    if ((mkdir(out, 0777) != 0 && errno != EEXIST) || (mkdir(depth_dir, 0777) != 0 && errno != EEXIST))
        return fail(2, out, "cannot create the output directory");

    for (int k = 0, done = 0; !done; k++) {
        if (!frame_path(path, sizeof path, dir, k) || stat(path, &st) != 0) {
            done = 1; /* the sequence ends: the pending poses come out */
            if ((s = dpvo_finish(p)) != DPVO_STATUS_OK) return fail(1, "finish", dpvo_status_message(s));
        } else {
            uint32_t w, h;
            unsigned char *px = decode_rgb(path, &w, &h);
            if (!px) {
                fprintf(stderr, "dpvo_run: frame %d skipped: %s: not a decodable 8-bit PNG\n", k, path);
                if ((s = dpvo_push_missing(p)) != DPVO_STATUS_OK) return fail(1, path, dpvo_status_message(s));
            } else {
                s = dpvo_push_frame(p, px, (size_t)w * h * 3, w, h, DPVO_PIXEL_RGB8);
                free(px);
                if (s != DPVO_STATUS_OK) return fail(2, path, dpvo_status_message(s));
                s = dpvo_depth_png(p, png, png_cap, &png_len);
                if (s != DPVO_STATUS_OK || !frame_path(path, sizeof path, depth_dir, k) || write_atomic(path, png, png_len) != 0)
                    return fail(1, path, "cannot write");
            }
        }
        dpvo_pose pose;
        bool has = false;
        while (dpvo_next_pose(p, &pose, &has) == DPVO_STATUS_OK && has) {
            if (poses_len + DPVO_KITTI_LINE_MAX + 1 > poses_cap && !(poses = realloc(poses, poses_cap *= 2)))
                return fail(1, "poses", strerror(errno));
            dpvo_pose_kitti_line(&pose, poses + poses_len, poses_cap - poses_len, &line_len);
            poses_len += line_len;
            poses[poses_len++] = '\n';
        }
    }
    snprintf(path, sizeof path, "%s/poses.txt", out);
    if (write_atomic(path, poses, poses_len) != 0) return fail(1, path, "cannot write");
    dpvo_close(p);
    free(poses);
    free(png);
    free(arena);
    free(image);
    return 0;
}
