// C++ over the C ABI: RAII owners of vidm's handles, errors as exceptions. Checks that the library
// loaded has this header's ABI, factorizes a synthetic clip with the bundled tiny model (a square
// agent moving across a gradient), then streams it.
//
//   cargo build --release -p vidm-c
//   c++ -std=c++17 bindings/c/examples/cpp/factorize.cpp -Ibindings/c/include -Ltarget/release
//       -lvidm_c -Wl,-rpath,$PWD/target/release -o factorize && ./factorize     (one command line)
// or against the installed library (tools/install-c.sh PREFIX) with CMakeLists.txt beside it.
#include "vidm.h"

#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace vidm {

inline void check(vidm_status status) {
    if (status != VIDM_OK) throw std::runtime_error(std::string("vidm: ") + vidm_last_error());
}

// A handle released by its vidm_*_free when the owner goes out of scope.
template <typename T, vidm_status (*Free)(T *)>
struct Deleter {
    void operator()(T *p) const { Free(p); }
};
using Factorizer = std::unique_ptr<vidm_factorizer, Deleter<vidm_factorizer, vidm_factorizer_free>>;
using Result = std::unique_ptr<vidm_result, Deleter<vidm_result, vidm_result_free>>;
using Results = std::unique_ptr<vidm_results, Deleter<vidm_results, vidm_results_free>>;
using Stream = std::unique_ptr<vidm_stream, Deleter<vidm_stream, vidm_stream_free>>;

// The library loaded at run time can run a program built against this header.
inline void check_abi() {
    const uint32_t abi = vidm_abi_version();
    // Same major, and (so compared as one number) a minor at least the header's.
    if (abi >> 16 != VIDM_ABI_MAJOR || abi < (uint32_t(VIDM_ABI_MAJOR) << 16 | VIDM_ABI_MINOR))
        throw std::runtime_error("vidm: the library's ABI is " + std::to_string(abi >> 16) + "." +
                                 std::to_string(abi & 0xffff) + ", this program needs " +
                                 std::to_string(VIDM_ABI_MAJOR) + "." + std::to_string(VIDM_ABI_MINOR) + " or a later minor");
}

inline Factorizer make_factorizer(const vidm_options &options) {
    vidm_factorizer *f = nullptr;
    check(vidm_factorizer_new(&options, &f));
    return Factorizer(f);
}

inline std::vector<uint8_t> env(const vidm_result *r) {
    const uint8_t *data = nullptr;
    size_t len = 0;
    check(vidm_result_env(r, &data, &len));
    return std::vector<uint8_t>(data, data + len);
}

}  // namespace vidm

int main() try {
    const uint32_t w = 48, h = 40;
    const size_t count = 4;
    std::vector<std::vector<uint8_t>> frames(count), masks(count);
    std::vector<vidm_image> frame_images, mask_images;
    for (size_t i = 0; i < count; i++) {
        frames[i].resize(w * h * 3);
        masks[i].assign(w * h, 0);
        for (uint32_t y = 0; y < h; y++)
            for (uint32_t x = 0; x < w; x++) {
                uint8_t *p = &frames[i][(y * w + x) * 3];
                bool agent = x >= 8 + 8 * i && x < 20 + 8 * i && y >= 12 && y < 28;
                p[0] = agent ? 200 : uint8_t(x * 5), p[1] = agent ? 40 : uint8_t(y * 6), p[2] = 90;
                masks[i][y * w + x] = agent ? 255 : 0;
            }
        frame_images.push_back({frames[i].data(), w, h, w * 3, VIDM_RGB8});
        mask_images.push_back({masks[i].data(), w, h, w, VIDM_MONO8});
    }

    vidm::check_abi();
    vidm_options options = vidm_options_default();  // weights NULL: the bundled tiny model
    options.steps = 5;
    options.seed = 1;
    vidm::Factorizer factorizer = vidm::make_factorizer(options);
    std::printf("vidm %s, ABI %u.%u\n", vidm_version(), vidm_abi_version() >> 16, vidm_abi_version() & 0xffff);

    vidm_results *raw = nullptr;
    vidm::check(vidm_factorize_clip(factorizer.get(), frame_images.data(), mask_images.data(), count, &raw));
    vidm::Results results(raw);
    for (size_t i = 0; i < count; i++) {
        const vidm_result *r = nullptr;
        vidm::check(vidm_results_get(results.get(), i, &r));
        unsigned char has = 0;
        uint32_t x = 0, y = 0, side = 0;
        vidm::check(vidm_result_point(r, &has, &x, &y));
        vidm::check(vidm_result_size(r, &side, &side));
        std::printf("frame %zu: %ux%u env, %zu bytes, agent top %s (%u, %u)\n", i, side, side, vidm::env(r).size(),
                    has ? "at" : "none", x, y);
    }

    {
        vidm_stream *s = nullptr;
        vidm::check(vidm_stream_new(factorizer.get(), 30.0, &s));
        vidm::Stream stream(s);  // freed before the factorizer, which it borrows
        for (size_t i = 0; i < count; i++) {
            vidm_result *pushed = nullptr;
            vidm::check(vidm_stream_push(stream.get(), &frame_images[i], &mask_images[i], &pushed));
            vidm::Result r(pushed);
            vidm_timings t;
            vidm::check(vidm_result_timings(r.get(), &t));
            std::printf("push %zu: preprocess %.2f encode %.2f sample %.2f decode %.2f ms\n", i, t.preprocess_ms,
                        t.encode_ms, t.sample_ms, t.decode_ms);
        }
    }
    return 0;
} catch (const std::exception &e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
}
