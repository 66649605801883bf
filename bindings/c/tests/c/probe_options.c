/* vidm_factorizer_new: every numeric field of vidm_options at the probe values (probe.h). A build
 * that succeeds is freed at once; the temporal baseline stands in where the field is not VIDM's. */
#include "probe.h"

static vidm_options base(const char *inpainter) {
    vidm_options o = vidm_options_default();
    o.inpainter = inpainter;
    o.steps = 2;
    o.size = 32;
    return o;
}

static void build(const char *what, double value, vidm_options o) {
    vidm_factorizer *f = NULL;
    probe(what, value, vidm_factorizer_new(&o, &f), f);
    vidm_factorizer_free(f);
}

int main(void) {
    for (size_t i = 0; i < UNSIGNED_COUNT; i++) {
        uint64_t v = UNSIGNED[i];
        uint32_t v32 = v > UINT32_MAX ? UINT32_MAX : (uint32_t)v;
        vidm_options o;
        if (v32 > 1) { /* VIDM's steps 0 is the model's own 200 and 1 a valid run: the bounds are the probe */
            o = base(NULL), o.steps = v32, build("steps", v32, o);
        }
        o = base("temporal"), o.batch = v32, build("batch", v32, o);
        o = base("temporal"), o.size = v32, build("size", v32, o);
        o = base("temporal"), o.dilation = v32, build("dilation", v32, o);
        o = base("temporal"), o.dot_radius = v32, build("dot_radius", v32, o);
        o = base("temporal"), o.seed = v, build("seed", (double)v, o);
        o = base("temporal"), o.full_frame = (uint8_t)v, build("full_frame", (uint8_t)v, o);
        o = base("temporal"), o.segmenter = "../../tests/fixtures/deeplab/resnet101-reduced.pth", o.seg_size = v32;
        build("seg_size", v32, o);
        static const uint32_t classes[] = {1};
        o.seg_size = 64, o.agent_classes = classes, o.agent_class_count = (size_t)v;
        if (v <= 1 || v > PTRDIFF_MAX / sizeof(uint32_t)) /* a count past the array is the host's bug */
            build("agent_class_count", (double)v, o);
    }
    for (size_t i = 0; i < DOUBLE_COUNT; i++) {
        double v = DOUBLES[i];
        vidm_options o = base(NULL);
        o.eta = v;
        if (!(v >= 0.0 && v <= 1.0) || v == 0.0) /* the valid ones: 0 (and -0) builds once */
            build("eta", v, o);
        o = base("temporal"), o.fps = v, build("fps", v, o);
    }
    return probed("vidm_factorizer_new");
}
