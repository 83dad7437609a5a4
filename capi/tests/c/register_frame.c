/* Registers one recorded KITTI frame through the C ABI and checks the result.
 *
 * Usage: register_frame DIR
 * DIR holds the raw buffers written by capi/tests/c_program.rs:
 *   meta.txt         n_points width height fx fy cx cy seed
 *                    C Hr Wr stride_r Hc Wc stride_c weights_len
 *                    gt pose (16 doubles, row-major LiDAR -> camera)
 *                    max_rre_deg max_rte_m
 *                    window_start window_width (the true azimuth window, map columns)
 *   points.f32       n_points x 4 (the sweep the map is projected from)
 *   pose_points.f32  n_points x 4 (the same points as the pose sees them)
 *   image.rgb        width x height x 3
 *   feat_r.f32, feat_c.f32, weights.f32
 *
 * Prints one line per check ("ok ..." or "FAIL ..."), the pose ("pose=" 16 numbers), the errors
 * against the ground truth, and the stack the registration call used on a painted thread stack;
 * exits 0 only if every check passed. */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "eepnet.h"

static int failures = 0;
static int passes = 0;

static void check(int ok, const char *what) {
    if (ok) {
        passes++;
        printf("ok %s\n", what);
    } else {
        failures++;
        printf("FAIL %s\n", what);
    }
}

static void check_status(EepnetStatus got, EepnetStatus want, const char *what) {
    char line[256];
    snprintf(line, sizeof line, "%s -> %s", what, eepnet_status_str(got));
    check(got == want, line);
    if (got != want) {
        printf("     expected %s\n", eepnet_status_str(want));
    }
}

static void *read_file(const char *dir, const char *name, size_t elem, size_t *count) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "cannot open %s\n", path);
        exit(2);
    }
    fseek(f, 0, SEEK_END);
    long bytes = ftell(f);
    fseek(f, 0, SEEK_SET);
    if (bytes <= 0 || (size_t)bytes % elem != 0) {
        fprintf(stderr, "%s: %ld bytes is not a whole number of %zu-byte elements\n", path,
                bytes, elem);
        exit(2);
    }
    void *buf = malloc((size_t)bytes);
    if (!buf || fread(buf, 1, (size_t)bytes, f) != (size_t)bytes) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    *count = (size_t)bytes / elem;
    return buf;
}

/* Everything one eepnet_register call needs. */
struct call {
    EepnetWorkspace *ws;
    EepnetSweep sweep;
    EepnetImage image;
    EepnetFeatures features;
    EepnetWeights weights;
    uint64_t seed;
    EepnetResult result;
    EepnetStatus status;
};

static void *run_call(void *arg) {
    struct call *c = arg;
    c->status = eepnet_register(c->ws, &c->sweep, &c->image, &c->features, &c->weights, c->seed,
                                &c->result);
    return NULL;
}

static void *run_nothing(void *arg) {
    return arg;
}

#define PAINT 0xA5
#define THREAD_STACK (8u << 20)

/* Runs fn(arg) on a thread whose stack is a painted buffer; returns the bytes of it that were
 * written (from the top down to the deepest touched byte), or 0 on a pthread failure. */
static size_t painted_run(void *(*fn)(void *), void *arg) {
    unsigned char *stack = aligned_alloc(4096, THREAD_STACK);
    if (!stack) {
        return 0;
    }
    memset(stack, PAINT, THREAD_STACK);
    pthread_attr_t attr;
    pthread_t th;
    size_t used = 0;
    if (pthread_attr_init(&attr) == 0 && pthread_attr_setstack(&attr, stack, THREAD_STACK) == 0 &&
        pthread_create(&th, &attr, fn, arg) == 0) {
        pthread_join(th, NULL);
        size_t low = 0;
        while (low < THREAD_STACK && stack[low] == PAINT) {
            low++;
        }
        used = THREAD_STACK - low;
    }
    pthread_attr_destroy(&attr);
    free(stack);
    return used;
}

/* Static x-y-z Euler angles of R (row-major 3x3 inside a 4x4), as eepnet_core::protocol::metrics. */
static double rre_deg(const double *gt, const double *est) {
    double d[3][3];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++) {
                s += gt[4 * k + i] * est[4 * k + j]; /* R_gt^T R_est */
            }
            d[i][j] = s;
        }
    }
    double sb = -d[2][0];
    sb = sb > 1.0 ? 1.0 : (sb < -1.0 ? -1.0 : sb);
    double a, b = asin(sb), g;
    if (fabs(sb) < 1.0 - 1e-12) {
        a = atan2(d[2][1], d[2][2]);
        g = atan2(d[1][0], d[0][0]);
    } else {
        a = atan2(-d[1][2], d[1][1]);
        g = 0.0;
    }
    return (fabs(a) + fabs(b) + fabs(g)) * 180.0 / 3.14159265358979323846;
}

static double rte_m(const double *gt, const double *est) {
    double s = 0.0;
    for (int i = 0; i < 3; i++) {
        double d = gt[4 * i + 3] - est[4 * i + 3];
        s += d * d;
    }
    return sqrt(s);
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s DIR\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1];

    /* Inputs. */
    char path[4096];
    snprintf(path, sizeof path, "%s/meta.txt", dir);
    FILE *meta = fopen(path, "r");
    if (!meta) {
        fprintf(stderr, "cannot open %s\n", path);
        return 2;
    }
    size_t n_points, weights_len;
    unsigned width, height, dim, hr, wr, sr, hc, wc, sc;
    double fx, fy, cx, cy, gt[16], max_rre, max_rte;
    unsigned long long seed;
    unsigned window_start, window_width;
    int got = fscanf(meta, "%zu %u %u %lf %lf %lf %lf %llu %u %u %u %u %u %u %u %zu", &n_points,
                     &width, &height, &fx, &fy, &cx, &cy, &seed, &dim, &hr, &wr, &sr, &hc, &wc,
                     &sc, &weights_len);
    for (int i = 0; i < 16; i++) {
        got += fscanf(meta, "%lf", &gt[i]);
    }
    got += fscanf(meta, "%lf %lf", &max_rre, &max_rte);
    got += fscanf(meta, "%u %u", &window_start, &window_width);
    fclose(meta);
    if (got != 16 + 16 + 2 + 2) {
        fprintf(stderr, "%s: expected 36 numbers, read %d\n", path, got);
        return 2;
    }
    size_t n_pts4, n_pose4, n_rgb, n_fr, n_fc, n_w;
    float *points = read_file(dir, "points.f32", sizeof(float), &n_pts4);
    float *pose_points = read_file(dir, "pose_points.f32", sizeof(float), &n_pose4);
    uint8_t *rgb = read_file(dir, "image.rgb", 1, &n_rgb);
    float *feat_r = read_file(dir, "feat_r.f32", sizeof(float), &n_fr);
    float *feat_c = read_file(dir, "feat_c.f32", sizeof(float), &n_fc);
    float *weights = read_file(dir, "weights.f32", sizeof(float), &n_w);
    check(n_pts4 == 4 * n_points && n_pose4 == 4 * n_points, "point files hold n_points x 4");

    /* The configuration agrees with the inputs. */
    EepnetConfigInfo cfg = eepnet_config();
    check(cfg.workspace_bytes == eepnet_workspace_size(), "config reports the workspace size");
    check(cfg.workspace_align == eepnet_workspace_align(), "config reports the alignment");
    check(cfg.descriptor_dim == dim && cfg.weights_len == n_w && n_w == weights_len,
          "descriptor width and weight count match the config");
    check(cfg.map_height == hr && cfg.map_width == wr && cfg.crop_height == hc &&
              cfg.crop_width == wc,
          "feature maps cover the map and the crop");
    printf("workspace_bytes=%zu workspace_align=%zu\n", cfg.workspace_bytes, cfg.workspace_align);

    /* Workspace memory from the caller. */
    size_t align = eepnet_workspace_align();
    size_t bytes = eepnet_workspace_size();
    size_t alloc = (bytes + align) / align * align; /* a multiple of align, with room to spare */
    unsigned char *memory = aligned_alloc(align, alloc);
    if (!memory) {
        fprintf(stderr, "cannot allocate %zu bytes\n", alloc);
        return 2;
    }
    memset(memory, 0, alloc);
    EepnetWorkspace *ws = NULL;

    struct call c;
    memset(&c, 0, sizeof c);
    c.sweep = (EepnetSweep){.points = points, .n_points = n_points, .pose_points = pose_points,
                            .rings = NULL};
    c.image = (EepnetImage){.rgb = rgb, .len = n_rgb, .width = width, .height = height,
                            .stride = 3 * width, .fx = fx, .fy = fy, .cx = cx, .cy = cy};
    c.features.reflectance = (EepnetFeatureMap){.data = feat_r, .len = n_fr, .channels = dim,
                                                .height = hr, .width = wr, .stride = sr};
    c.features.camera = (EepnetFeatureMap){.data = feat_c, .len = n_fc, .channels = dim,
                                           .height = hc, .width = wc, .stride = sc};
    c.features.window_start = window_start;
    c.features.window_width = window_width;
    c.weights = (EepnetWeights){.data = weights, .len = n_w};
    c.seed = seed;

    /* Bad calls before the workspace exists. */
    check_status(eepnet_register((EepnetWorkspace *)memory, &c.sweep, &c.image, &c.features, &c.weights, seed,
                                 &c.result),
                 EEPNET_STATUS_NOT_A_WORKSPACE, "register on memory never initialised");
    check_status(eepnet_workspace_init(NULL, bytes, &ws), EEPNET_STATUS_NULL_POINTER,
                 "init with NULL memory");
    check_status(eepnet_workspace_init(memory, bytes, NULL), EEPNET_STATUS_NULL_POINTER,
                 "init with NULL out");
    check_status(eepnet_workspace_init(memory + 4, bytes, &ws), EEPNET_STATUS_MISALIGNED,
                 "init on memory + 4");
    check_status(eepnet_workspace_init(memory, bytes - 1, &ws),
                 EEPNET_STATUS_WORKSPACE_MEMORY_TOO_SMALL, "init with one byte short");
    check(ws == NULL, "failed inits leave the handle alone");
    check_status(eepnet_workspace_init(memory, bytes, &ws), EEPNET_STATUS_OK, "init");
    check(ws == (EepnetWorkspace *)memory, "the handle is the memory");
    c.ws = ws;

    /* Bad calls on a good workspace: each returns its status and writes a zeroed result. */
    struct call bad = c;
    bad.weights.len = n_w - 1;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_MATCH_WEIGHTS_LENGTH, "weights one short");
    check(bad.result.status == bad.status && bad.result.detail[0] == n_w &&
              bad.result.detail[1] == n_w - 1 && bad.result.pose[15] == 0.0,
          "the result carries the status and needed/got");
    bad = c;
    bad.sweep.points = (const float *)((const char *)points + 2);
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_MISALIGNED, "points pointer misaligned");
    bad = c;
    bad.sweep.points = NULL;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_NULL_POINTER, "NULL points");
    bad = c;
    bad.sweep.n_points = cfg.max_points + 1;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_WORKSPACE_TOO_SMALL, "more points than max_points");
    bad = c;
    bad.image.stride = 3 * width + 4;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_IMAGE_STRIDE, "padded image stride");
    bad = c;
    bad.image.len = n_rgb - 1;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_FRONTEND_BUFFER_TOO_SMALL, "image one byte short");
    bad = c;
    bad.features.camera.channels = dim / 2;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_FEATURE_SHAPE, "camera features with C / 2 channels");
    bad = c;
    bad.features.reflectance.len = n_fr - 1;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_FRONTEND_BUFFER_TOO_SMALL,
                 "reflectance features one short");
    bad = c;
    bad.features.window_start = wr;
    bad.features.window_width = 1;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_WINDOW_OUT_OF_MAP, "window starting past the map");
    check(bad.result.detail[0] == wr && bad.result.detail[2] == wr,
          "the window's result carries start and map width");
    bad = c;
    bad.features.window_width = wr + 1;
    run_call(&bad);
    check_status(bad.status, EEPNET_STATUS_WINDOW_OUT_OF_MAP, "window wider than the map");
    check_status(eepnet_register(ws, &c.sweep, &c.image, &c.features, &c.weights, seed, NULL),
                 EEPNET_STATUS_NULL_POINTER, "NULL result");
    check(strcmp(eepnet_status_str(10), "unknown status") == 0, "status 10 is unknown");

    /* The frame, on a painted stack. */
    size_t idle = painted_run(run_nothing, NULL);
    size_t used = painted_run(run_call, &c);
    check(used > 0 && idle > 0, "painted-stack thread ran");
    check_status(c.status, EEPNET_STATUS_OK, "register the frame");
    check(c.result.status == EEPNET_STATUS_OK, "result status is OK");
    printf("stack_thread_idle_bytes=%zu stack_thread_register_bytes=%zu stack_register_bytes=%zu\n",
           idle, used, used - idle);
    printf("pose=");
    for (int i = 0; i < 16; i++) {
        printf("%.17g%s", c.result.pose[i], i < 15 ? " " : "\n");
    }
    double rre = rre_deg(gt, c.result.pose), rte = rte_m(gt, c.result.pose);
    printf("matches=%u correspondences=%u inliers=%u iterations=%u rms_px=%.4f rre_deg=%.4f "
           "rte_m=%.4f\n",
           c.result.matches, c.result.correspondences, c.result.inliers, c.result.iterations,
           c.result.rms_px, rre, rte);
    check(rre < max_rre && rte < max_rte, "pose within the bounds against the ground truth");
    check(c.result.pose[12] == 0.0 && c.result.pose[15] == 1.0, "last pose row is 0 0 0 1");
    check(c.result.inliers >= 8 && c.result.inliers <= c.result.correspondences &&
              c.result.correspondences <= c.result.matches,
          "inliers <= correspondences <= matches");

    /* Same input and seed, same pose, bit for bit (now on the main thread). */
    struct call again = c;
    memset(&again.result, 0, sizeof again.result);
    run_call(&again);
    check(again.status == EEPNET_STATUS_OK &&
              memcmp(again.result.pose, c.result.pose, sizeof c.result.pose) == 0,
          "a second call gives the identical pose");

    free(memory);
    free(points);
    free(pose_points);
    free(rgb);
    free(feat_r);
    free(feat_c);
    free(weights);
    printf("%d passed, %d failed\n", passes, failures);
    return failures == 0 ? 0 : 1;
}
