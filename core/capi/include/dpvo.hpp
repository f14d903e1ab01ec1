// dpvo.hpp: a C++17 RAII wrapper over dpvo.h. A dpvo::Pipeline owns its
// arena (heap, aligned to DPVO_ARENA_ALIGN) and closes itself; every status
// other than DPVO_STATUS_OK is thrown as dpvo::Error. The flash image bytes
// must outlive the Pipeline. On a device without a heap, use dpvo.h directly.
#ifndef DPVO_HPP
#define DPVO_HPP

#include <cstddef>
#include <cstdint>
#include <memory>
#include <new>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "dpvo.h"

namespace dpvo {

/// A status other than DPVO_STATUS_OK, with its static message.
class Error : public std::runtime_error {
  public:
    explicit Error(dpvo_status s) : std::runtime_error(dpvo_status_message(s)), status(s) {}
    dpvo_status status;
};

inline void check(dpvo_status s) {
    if (s != DPVO_STATUS_OK) throw Error(s);
}

/// One pipeline: frames in, poses and depth maps out (see dpvo.h).
class Pipeline {
  public:
    /// Opens `image` (which must outlive this object); frames at network size
    /// and, unless 0 x 0, at `camera_width` x `camera_height`.
    Pipeline(const std::uint8_t *image, std::size_t image_len, std::uint32_t camera_width = 0, std::uint32_t camera_height = 0) {
        std::size_t len = 0;
        check(dpvo_arena_size(image, image_len, camera_width, camera_height, &len));
        arena_.reset(static_cast<std::uint8_t *>(::operator new(len, std::align_val_t(DPVO_ARENA_ALIGN))));
        check(dpvo_open(image, image_len, camera_width, camera_height, arena_.get(), len, &p_));
        check(dpvo_network_size(p_, &width_, &height_));
    }
    Pipeline(const Pipeline &) = delete;
    Pipeline &operator=(const Pipeline &) = delete;
    ~Pipeline() { dpvo_close(p_); }

    std::uint32_t width() const { return width_; }
    std::uint32_t height() const { return height_; }

    void push(const std::uint8_t *pixels, std::size_t len, std::uint32_t w, std::uint32_t h, std::uint32_t format = DPVO_PIXEL_RGB8) {
        check(dpvo_push_frame(p_, pixels, len, w, h, format));
    }
    void push_missing() { check(dpvo_push_missing(p_)); }
    void finish() { check(dpvo_finish(p_)); }

    /// The next pose not yet read, or none.
    std::optional<dpvo_pose> next_pose() {
        dpvo_pose pose;
        bool has = false;
        check(dpvo_next_pose(p_, &pose, &has));
        return has ? std::optional<dpvo_pose>(pose) : std::nullopt;
    }

    /// The last frame's depth map, width() x height() floats, network units.
    std::vector<float> depth() {
        std::vector<float> d(std::size_t(width_) * height_);
        check(dpvo_depth(p_, d.data(), d.size()));
        return d;
    }

    /// The last frame's depth map as the PNG `dpvo run` writes.
    std::vector<std::uint8_t> depth_png() {
        std::size_t size = 0, written = 0;
        check(dpvo_depth_png_size(p_, &size));
        std::vector<std::uint8_t> png(size);
        check(dpvo_depth_png(p_, png.data(), png.size(), &written));
        png.resize(written);
        return png;
    }

    /// `pose` as a line of poses.txt (no newline).
    static std::string kitti_line(const dpvo_pose &pose) {
        char line[DPVO_KITTI_LINE_MAX];
        std::size_t len = 0;
        check(dpvo_pose_kitti_line(&pose, line, sizeof line, &len));
        return std::string(line, len);
    }

  private:
    struct Free {
        void operator()(std::uint8_t *a) const { ::operator delete(a, std::align_val_t(DPVO_ARENA_ALIGN)); }
    };
    std::unique_ptr<std::uint8_t, Free> arena_;
    dpvo_pipeline *p_ = nullptr;
    std::uint32_t width_ = 0, height_ = 0;
};

}  // namespace dpvo

#endif
