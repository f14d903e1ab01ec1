// dpvo_run_cpp FLASH DIR NN OUT: dpvo_run.c through the C++ wrapper
// (dpvo.hpp): the same outputs, the same bytes as `dpvo run` (an undecodable
// frame is a missing frame; the first frame must decode here).
#include <png.h>
#include <sys/stat.h>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>
#include <vector>

#include "dpvo.hpp"

static bool decode_rgb(const std::string &path, std::vector<std::uint8_t> &px, std::uint32_t &w, std::uint32_t &h) {
    png_image img{};
    img.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_file(&img, path.c_str())) return false;
    img.format = PNG_FORMAT_RGB;
    px.resize(PNG_IMAGE_SIZE(img));
    w = img.width;
    h = img.height;
    return png_image_finish_read(&img, nullptr, px.data(), 0, nullptr) != 0;
}

static void write_file(const std::string &path, const void *data, std::size_t len) {
    std::ofstream(path + ".tmp", std::ios::binary).write(static_cast<const char *>(data), std::streamsize(len));
    if (std::rename((path + ".tmp").c_str(), path.c_str()) != 0) throw std::runtime_error(path + ": cannot write");
}

static std::string frame_path(const std::string &dir, int k) {
    char name[16];
    std::snprintf(name, sizeof name, "/%06d.png", k);
    return dir + name;
}

int main(int argc, char **argv) try {
    if (argc != 5) throw std::invalid_argument("usage: dpvo_run_cpp FLASH DIR NN OUT");
    const std::string out = argv[4], seq = std::string(argv[2]) + "/sequences/" + argv[3];
    struct stat st;
    const std::string dir = seq + (stat((seq + "/image_2").c_str(), &st) == 0 ? "/image_2" : "/image_0");
    std::ifstream f(argv[1], std::ios::binary);
    std::vector<std::uint8_t> image{std::istreambuf_iterator<char>(f), {}};
    std::vector<std::uint8_t> px;
    std::uint32_t w = 0, h = 0;
    if (!decode_rgb(frame_path(dir, 0), px, w, h)) throw std::invalid_argument(frame_path(dir, 0) + ": not a decodable PNG");
    dpvo::Pipeline vo(image.data(), image.size(), w, h);
    mkdir(out.c_str(), 0777);
    mkdir((out + "/depth").c_str(), 0777);
    std::string poses;
    for (int k = 0;; k++) {
        bool last = stat(frame_path(dir, k).c_str(), &st) != 0;
        if (last) {
            vo.finish();
        } else {
            if (!decode_rgb(frame_path(dir, k), px, w, h)) {
                std::cerr << "dpvo_run_cpp: frame " << k << " skipped: " << frame_path(dir, k) << ": not a decodable PNG\n";
                vo.push_missing();
            } else {
                vo.push(px.data(), px.size(), w, h);
                auto png = vo.depth_png();
                write_file(frame_path(out + "/depth", k), png.data(), png.size());
            }
        }
        while (auto pose = vo.next_pose()) poses += dpvo::Pipeline::kitti_line(*pose) + "\n";
        if (last) break;
    }
    write_file(out + "/poses.txt", poses.data(), poses.size());
    return 0;
} catch (const dpvo::Error &e) {
    std::cerr << "dpvo_run_cpp: " << e.what() << "\n";
    return 2;
} catch (const std::exception &e) {
    std::cerr << "dpvo_run_cpp: " << e.what() << "\n";
    return 2;
}
