/* bad_inputs FLASH: every bad input through the C interface gets its own
 * status, and the library writes nothing past a buffer. Every buffer is
 * allocated at exactly its stated size, so a memory checker (valgrind, which
 * sees the library's own stores, or AddressSanitizer for this file's) flags
 * any byte written or read beyond it. Exit 0 when every check holds. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dpvo.h"

static int failures = 0;

#define EXPECT(call, want)                                                                      \
    do {                                                                                        \
        dpvo_status got_ = (call);                                                              \
        if (got_ != (want)) {                                                                   \
            fprintf(stderr, "%s:%d: %s gave %d (%s), want %s\n", __FILE__, __LINE__, #call,     \
                    (int)got_, dpvo_status_message(got_), #want);                               \
            failures++;                                                                         \
        }                                                                                       \
    } while (0)

static unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    *len = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *buf = malloc(*len);
    if (buf && fread(buf, 1, *len, f) != *len) { free(buf); buf = NULL; }
    fclose(f);
    return buf;
}

/* `len` bytes at `skew` past a malloc'd block's start (glibc aligns blocks
 * to 16 = DPVO_ARENA_ALIGN), the block ending exactly at the last byte. */
static unsigned char *exact(size_t len, size_t skew, void **block) {
    unsigned char *b = malloc(len + skew);
    *block = b;
    return b ? b + skew : NULL;
}

int main(int argc, char **argv) {
    size_t image_len = 0, size = 0;
    unsigned char *image = argc == 2 ? read_file(argv[1], &image_len) : NULL;
    if (!image) { fprintf(stderr, "usage: bad_inputs FLASH\n"); return 2; }
    dpvo_pipeline *p = NULL;
    void *block;

    EXPECT(dpvo_arena_size(NULL, image_len, 0, 0, &size), DPVO_STATUS_NULL_POINTER);
    EXPECT(dpvo_arena_size(image, image_len, 0, 0, NULL), DPVO_STATUS_NULL_POINTER);
    EXPECT(dpvo_arena_size(image, 40, 0, 0, &size), DPVO_STATUS_IMAGE_TRUNCATED);
    EXPECT(dpvo_arena_size(image, image_len, 7, 0, &size), DPVO_STATUS_BAD_CAMERA_SIZE);
    unsigned char *corrupt = malloc(image_len);
    memcpy(corrupt, image, image_len);
    corrupt[image_len - 3] ^= 0x40;
    EXPECT(dpvo_arena_size(corrupt, image_len, 0, 0, &size), DPVO_STATUS_IMAGE_CRC_MISMATCH);
    memcpy(corrupt, "NOPE", 4);
    EXPECT(dpvo_arena_size(corrupt, image_len, 0, 0, &size), DPVO_STATUS_IMAGE_BAD_MAGIC);
    free(corrupt);
    EXPECT(dpvo_arena_size(image, image_len, 0, 0, &size), DPVO_STATUS_OK);

    unsigned char *arena = exact(size - 1, 0, &block);
    EXPECT(dpvo_open(image, image_len, 0, 0, arena, size - 1, &p), DPVO_STATUS_ARENA_TOO_SMALL);
    free(block);
    arena = exact(size, 1, &block);
    EXPECT(dpvo_open(image, image_len, 0, 0, arena, size, &p), DPVO_STATUS_ARENA_MISALIGNED);
    free(block);
    EXPECT(dpvo_open(image, image_len, 0, 0, NULL, size, &p), DPVO_STATUS_NULL_POINTER);
    if (p != NULL) { fprintf(stderr, "a refused open wrote a handle\n"); failures++; }
    EXPECT(dpvo_push_missing(NULL), DPVO_STATUS_NULL_POINTER);

    arena = exact(size, 0, &block);
    EXPECT(dpvo_open(image, image_len, 0, 0, arena, size, &p), DPVO_STATUS_OK);
    uint32_t w = 0, h = 0;
    EXPECT(dpvo_network_size(p, &w, NULL), DPVO_STATUS_NULL_POINTER);
    EXPECT(dpvo_network_size(p, &w, &h), DPVO_STATUS_OK);
    size_t n = (size_t)w * h, rgb = n * 3;
    unsigned char *frame = malloc(rgb);
    for (size_t i = 0; i < rgb; i++) frame[i] = (unsigned char)(i * 7 + i / 97);
    unsigned char *short_frame = malloc(rgb - 1);
    memcpy(short_frame, frame, rgb - 1);
    EXPECT(dpvo_push_frame(p, short_frame, rgb - 1, w, h, DPVO_PIXEL_RGB8), DPVO_STATUS_BAD_FRAME_LENGTH);
    EXPECT(dpvo_push_frame(p, frame, rgb, w + 1, h, DPVO_PIXEL_RGB8), DPVO_STATUS_BAD_FRAME_SIZE);
    EXPECT(dpvo_push_frame(p, frame, rgb, w, h, DPVO_PIXEL_GRAY8), DPVO_STATUS_BAD_FRAME_LENGTH);
    EXPECT(dpvo_push_frame(p, frame, rgb, w, h, 2), DPVO_STATUS_BAD_PIXEL_FORMAT);
    EXPECT(dpvo_push_frame(p, NULL, rgb, w, h, DPVO_PIXEL_RGB8), DPVO_STATUS_NULL_POINTER);
    float *depth = malloc(n * sizeof(float)), *short_depth = malloc((n - 1) * sizeof(float));
    EXPECT(dpvo_depth(p, depth, n), DPVO_STATUS_NO_DEPTH);

    dpvo_pose pose;
    bool has;
    size_t png_size = 0, written = 0;
    EXPECT(dpvo_depth_png_size(p, &png_size), DPVO_STATUS_OK);
    unsigned char *png = malloc(png_size), *short_png = malloc(png_size - 1);
    char *line = malloc(DPVO_KITTI_LINE_MAX), *short_line = malloc(20);
    for (int k = 0; k < 4; k++) {
        frame[k] ^= 0x55;
        EXPECT(dpvo_push_frame(p, frame, rgb, w, h, DPVO_PIXEL_RGB8), DPVO_STATUS_OK);
        EXPECT(dpvo_depth(p, short_depth, n - 1), DPVO_STATUS_BUFFER_TOO_SMALL);
        EXPECT(dpvo_depth(p, depth, n), DPVO_STATUS_OK);
        EXPECT(dpvo_depth_png(p, short_png, png_size - 1, &written), DPVO_STATUS_BUFFER_TOO_SMALL);
        EXPECT(dpvo_depth_png(p, png, png_size, &written), DPVO_STATUS_OK);
        if (k == 0) EXPECT(dpvo_push_missing(p), DPVO_STATUS_POSES_UNREAD);
        while (dpvo_next_pose(p, &pose, &has) == DPVO_STATUS_OK && has) {
            EXPECT(dpvo_pose_kitti_line(&pose, short_line, 20, &written), DPVO_STATUS_BUFFER_TOO_SMALL);
            EXPECT(dpvo_pose_kitti_line(&pose, line, DPVO_KITTI_LINE_MAX, &written), DPVO_STATUS_OK);
        }
    }
    EXPECT(dpvo_finish(p), DPVO_STATUS_OK);
    while (dpvo_next_pose(p, &pose, &has) == DPVO_STATUS_OK && has) {}
    EXPECT(dpvo_push_frame(p, frame, rgb, w, h, DPVO_PIXEL_RGB8), DPVO_STATUS_FINISHED);
    dpvo_close(p);
    EXPECT(dpvo_depth(p, depth, n), DPVO_STATUS_BAD_HANDLE);
    for (int s = DPVO_STATUS_OK; s <= DPVO_STATUS_BUFFER_MISALIGNED; s++)
        if (dpvo_status_message(s) == NULL || strcmp(dpvo_status_message(s), "unknown status") == 0) {
            fprintf(stderr, "status %d has no message\n", s);
            failures++;
        }

    free(block);
    free(frame); free(short_frame); free(depth); free(short_depth);
    free(png); free(short_png); free(line); free(short_line); free(image);
    if (failures) fprintf(stderr, "%d checks failed\n", failures);
    return failures ? 1 : 0;
}
