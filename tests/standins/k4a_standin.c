/* A stand-in for the Azure Kinect Sensor SDK (k4a) and Body Tracking SDK (k4abt), compiled by the tests with gcc.
 *
 * One shared library exports the k4a_* and k4abt_* entry points the Python binding
 * (kinect_retarget/reader/sources/azure.py) calls, with the prototypes of k4a.h and
 * k4abt.h and the struct layouts of k4atypes.h (microsoft/Azure-Kinect-Sensor-SDK,
 * include/k4a/k4atypes.h) and k4abttypes.h (Body Tracking SDK 1.1.x, the version with
 * k4abt_tracker_configuration_t.model_path). The structs below are transcribed field
 * by field; static_asserts pin sizes and offsets and standin_offsetof() lets the
 * tests compare them with the Python ctypes declarations.
 *
 * Frames come from a text file the tests write from a real recorded take
 * (env K4A_STANDIN_FRAMES):  line 1 "k4a-standin 1 <frame count>", then per frame
 *   F <device timestamp usec> <body count>
 *   per body: B <body id>, then 32 lines  x y z (mm, +Y down)  qw qx qy qz  confidence
 * Failure injection: env K4A_STANDIN_FAIL = count0 | open | calibration | start_cameras |
 *   tracker_create | capture_failed | pop_failed | capture_timeout:N (the first N
 *   k4a_device_get_capture calls time out). Calls, with the configuration values the
 *   stand-in received, are appended to env K4A_STANDIN_LOG.
 */
#define _POSIX_C_SOURCE 199309L /* nanosleep */
#include <assert.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* k4atypes.h enums (only the values used here). */
typedef enum { K4A_RESULT_SUCCEEDED = 0, K4A_RESULT_FAILED, K4A_RESULT_UNSUPPORTED } k4a_result_t;
typedef enum { K4A_WAIT_RESULT_SUCCEEDED = 0, K4A_WAIT_RESULT_FAILED, K4A_WAIT_RESULT_TIMEOUT,
               K4A_WAIT_RESULT_UNSUPPORTED } k4a_wait_result_t;
typedef int k4a_image_format_t, k4a_color_resolution_t, k4a_depth_mode_t, k4a_fps_t, k4a_wired_sync_mode_t;
typedef int k4a_calibration_model_type_t, k4abt_sensor_orientation_t, k4abt_tracker_processing_mode_t;
typedef int k4abt_joint_confidence_level_t;
#define K4A_DEPTH_MODE_PASSIVE_IR 5
#define K4A_CALIBRATION_TYPE_NUM 4
#define K4ABT_JOINT_COUNT 32

/* K4A_DECLARE_HANDLE(x): typedef struct _x { size_t _rsvd; } * x; */
typedef struct _k4a_device_t { size_t _rsvd; int started; } *k4a_device_t;
typedef struct _k4a_capture_t { size_t _rsvd; int frame; } *k4a_capture_t;
typedef struct _k4abt_tracker_t { size_t _rsvd; int queue[8]; int head, tail; int shut; } *k4abt_tracker_t;
typedef struct _k4abt_frame_t { size_t _rsvd; int frame; } *k4abt_frame_t;

/* k4atypes.h: struct _k4a_device_configuration_t */
typedef struct _k4a_device_configuration_t {
    k4a_image_format_t color_format;
    k4a_color_resolution_t color_resolution;
    k4a_depth_mode_t depth_mode;
    k4a_fps_t camera_fps;
    bool synchronized_images_only;
    int32_t depth_delay_off_color_usec;
    k4a_wired_sync_mode_t wired_sync_mode;
    uint32_t subordinate_delay_off_master_usec;
    bool disable_streaming_indicator;
} k4a_device_configuration_t;

/* k4atypes.h: _k4a_calibration_extrinsics_t, k4a_calibration_intrinsic_parameters_t (union of 15 floats),
 * _k4a_calibration_intrinsics_t, _k4a_calibration_camera_t, _k4a_calibration_t */
typedef struct { float rotation[9]; float translation[3]; } k4a_calibration_extrinsics_t;
typedef union { float v[15]; } k4a_calibration_intrinsic_parameters_t;
typedef struct {
    k4a_calibration_model_type_t type;
    unsigned int parameter_count;
    k4a_calibration_intrinsic_parameters_t parameters;
} k4a_calibration_intrinsics_t;
typedef struct {
    k4a_calibration_extrinsics_t extrinsics;
    k4a_calibration_intrinsics_t intrinsics;
    int resolution_width;
    int resolution_height;
    float metric_radius;
} k4a_calibration_camera_t;
typedef struct {
    k4a_calibration_camera_t depth_camera_calibration;
    k4a_calibration_camera_t color_camera_calibration;
    k4a_calibration_extrinsics_t extrinsics[K4A_CALIBRATION_TYPE_NUM][K4A_CALIBRATION_TYPE_NUM];
    k4a_depth_mode_t depth_mode;
    k4a_color_resolution_t color_resolution;
} k4a_calibration_t;

/* k4atypes.h: k4a_float3_t (union xyz / v[3]); k4abttypes.h: k4a_quaternion_t (union wxyz / v[4]),
 * _k4abt_joint_t, _k4abt_skeleton_t, _k4abt_tracker_configuration_t (1.1.x, with model_path). */
typedef union { struct { float x, y, z; } xyz; float v[3]; } k4a_float3_t;
typedef union { struct { float w, x, y, z; } wxyz; float v[4]; } k4a_quaternion_t;
typedef struct {
    k4a_float3_t position;
    k4a_quaternion_t orientation;
    k4abt_joint_confidence_level_t confidence_level;
} k4abt_joint_t;
typedef struct { k4abt_joint_t joints[K4ABT_JOINT_COUNT]; } k4abt_skeleton_t;
typedef struct {
    k4abt_sensor_orientation_t sensor_orientation;
    k4abt_tracker_processing_mode_t processing_mode;
    int32_t gpu_device_id;
    const char *model_path;
} k4abt_tracker_configuration_t;

static_assert(sizeof(k4a_device_configuration_t) == 36, "k4a_device_configuration_t size");
static_assert(offsetof(k4a_device_configuration_t, synchronized_images_only) == 16, "sync flag offset");
static_assert(offsetof(k4a_device_configuration_t, depth_delay_off_color_usec) == 20, "delay offset");
static_assert(offsetof(k4a_device_configuration_t, disable_streaming_indicator) == 32, "indicator offset");
static_assert(sizeof(k4a_calibration_extrinsics_t) == 48, "extrinsics: 9 + 3 floats");
static_assert(sizeof(k4a_calibration_intrinsics_t) == 68, "intrinsics: type, count, 15 floats");
static_assert(sizeof(k4a_calibration_camera_t) == 128, "camera calibration size");
static_assert(sizeof(k4a_calibration_t) == 1032, "k4a_calibration_t size");
static_assert(offsetof(k4a_calibration_t, depth_mode) == 1024, "calibration depth_mode offset");
static_assert(sizeof(k4a_float3_t) == 12 && sizeof(k4a_quaternion_t) == 16, "vector sizes");
static_assert(sizeof(k4abt_joint_t) == 32, "k4abt_joint_t: float3, quaternion, enum");
static_assert(offsetof(k4abt_joint_t, orientation) == 12, "joint orientation offset");
static_assert(offsetof(k4abt_joint_t, confidence_level) == 28, "joint confidence offset");
static_assert(sizeof(k4abt_skeleton_t) == 32 * 32, "k4abt_skeleton_t: 32 joints");
static_assert(offsetof(k4abt_tracker_configuration_t, model_path) == (sizeof(void *) == 8 ? 16 : 12),
              "tracker configuration: pointer aligned after three ints");

/* ------------------------------------------------------------------ state */

typedef struct {
    uint64_t usec;
    int nbodies;
    uint32_t ids[6];
    k4abt_skeleton_t skeletons[6];
} frame_record;

static frame_record *g_frames;
static int g_frame_count = -1, g_loaded, g_next_capture, g_capture_calls;
static long g_live;
static k4a_depth_mode_t g_started_depth_mode = -1;

static void logf_(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void logf_(const char *fmt, ...) {
    const char *path = getenv("K4A_STANDIN_LOG");
    if (!path) return;
    FILE *f = fopen(path, "a");
    if (!f) return;
    va_list ap;
    va_start(ap, fmt);
    vfprintf(f, fmt, ap);
    va_end(ap);
    fputc('\n', f);
    fclose(f);
}

/* A wait that times out takes time, as the SDK's does (capped at 50 ms to keep the tests quick). */
static void wait_ms(int32_t timeout_in_ms) {
    int32_t ms = timeout_in_ms < 0 || timeout_in_ms > 50 ? 50 : timeout_in_ms;
    struct timespec ts = {0, (long)ms * 1000000L};
    nanosleep(&ts, NULL);
}

static int fail_is(const char *what) {
    const char *f = getenv("K4A_STANDIN_FAIL");
    return f && strcmp(f, what) == 0;
}

static int fail_count(const char *what) {
    const char *f = getenv("K4A_STANDIN_FAIL");
    size_t n = strlen(what);
    if (!f || strncmp(f, what, n) != 0 || f[n] != ':') return 0;
    return atoi(f + n + 1);
}

static int load_frames(void) {
    if (g_loaded) return g_frame_count >= 0;
    g_loaded = 1;
    const char *path = getenv("K4A_STANDIN_FRAMES");
    FILE *f = path ? fopen(path, "r") : NULL;
    char magic[32];
    int version = 0;
    if (!f) return 0;
    if (fscanf(f, "%31s %d %d", magic, &version, &g_frame_count) != 3 || strcmp(magic, "k4a-standin") != 0
        || version != 1 || g_frame_count < 0)
        goto bad;
    g_frames = calloc((size_t)g_frame_count + 1, sizeof(frame_record));
    for (int i = 0; i < g_frame_count; i++) {
        frame_record *r = &g_frames[i];
        unsigned long long usec;
        if (fscanf(f, " F %llu %d", &usec, &r->nbodies) != 2 || r->nbodies < 0 || r->nbodies > 6) goto bad;
        r->usec = usec;
        for (int b = 0; b < r->nbodies; b++) {
            if (fscanf(f, " B %u", &r->ids[b]) != 1) goto bad;
            for (int j = 0; j < K4ABT_JOINT_COUNT; j++) {
                k4abt_joint_t *jt = &r->skeletons[b].joints[j];
                if (fscanf(f, "%f %f %f %f %f %f %f %d", &jt->position.v[0], &jt->position.v[1], &jt->position.v[2],
                           &jt->orientation.v[0], &jt->orientation.v[1], &jt->orientation.v[2],
                           &jt->orientation.v[3], &jt->confidence_level) != 8)
                    goto bad;
            }
        }
    }
    fclose(f);
    return 1;
bad:
    fclose(f);
    g_frame_count = -1;
    return 0;
}

/* ------------------------------------------------------------------ k4a.h */

uint32_t k4a_device_get_installed_count(void) {
    logf_("k4a_device_get_installed_count");
    return fail_is("count0") ? 0 : 1;
}

k4a_result_t k4a_device_open(uint32_t index, k4a_device_t *device_handle) {
    logf_("k4a_device_open index=%u", index);
    if (!device_handle || index != 0 || fail_is("open")) return K4A_RESULT_FAILED;
    *device_handle = calloc(1, sizeof **device_handle);
    g_live++;
    return K4A_RESULT_SUCCEEDED;
}

void k4a_device_close(k4a_device_t device_handle) {
    logf_("k4a_device_close");
    if (device_handle) { free(device_handle); g_live--; }
}

k4a_result_t k4a_device_get_calibration(k4a_device_t device_handle, const k4a_depth_mode_t depth_mode,
                                        const k4a_color_resolution_t color_resolution, k4a_calibration_t *calibration) {
    logf_("k4a_device_get_calibration depth_mode=%d color_resolution=%d", depth_mode, color_resolution);
    if (!device_handle || !calibration || fail_is("calibration")) return K4A_RESULT_FAILED;
    memset(calibration, 0, sizeof *calibration);
    calibration->depth_camera_calibration.resolution_width = 640;
    calibration->depth_camera_calibration.resolution_height = 576;
    calibration->depth_camera_calibration.intrinsics.parameter_count = 14;
    calibration->depth_mode = depth_mode;
    calibration->color_resolution = color_resolution;
    return K4A_RESULT_SUCCEEDED;
}

k4a_result_t k4a_device_start_cameras(k4a_device_t device_handle, const k4a_device_configuration_t *c) {
    logf_("k4a_device_start_cameras color_format=%d color_resolution=%d depth_mode=%d camera_fps=%d "
          "synchronized_images_only=%d depth_delay_off_color_usec=%d wired_sync_mode=%d "
          "subordinate_delay_off_master_usec=%u disable_streaming_indicator=%d",
          c->color_format, c->color_resolution, c->depth_mode, c->camera_fps, (int)c->synchronized_images_only,
          c->depth_delay_off_color_usec, c->wired_sync_mode, c->subordinate_delay_off_master_usec,
          (int)c->disable_streaming_indicator);
    if (!device_handle || fail_is("start_cameras")) return K4A_RESULT_FAILED;
    if (c->depth_mode <= 0 || c->depth_mode >= K4A_DEPTH_MODE_PASSIVE_IR) return K4A_RESULT_FAILED;
    device_handle->started = 1;
    g_started_depth_mode = c->depth_mode;
    return K4A_RESULT_SUCCEEDED;
}

void k4a_device_stop_cameras(k4a_device_t device_handle) {
    logf_("k4a_device_stop_cameras");
    if (device_handle) device_handle->started = 0;
}

k4a_wait_result_t k4a_device_get_capture(k4a_device_t device_handle, k4a_capture_t *capture_handle,
                                         int32_t timeout_in_ms) {
    logf_("k4a_device_get_capture timeout=%d", timeout_in_ms);
    if (!device_handle || !capture_handle || !device_handle->started) return K4A_WAIT_RESULT_FAILED;
    if (fail_is("capture_failed")) return K4A_WAIT_RESULT_FAILED;
    if (g_capture_calls++ < fail_count("capture_timeout")) { wait_ms(timeout_in_ms); return K4A_WAIT_RESULT_TIMEOUT; }
    if (!load_frames()) return K4A_WAIT_RESULT_FAILED;
    if (g_next_capture >= g_frame_count) { wait_ms(timeout_in_ms); return K4A_WAIT_RESULT_TIMEOUT; }
    *capture_handle = calloc(1, sizeof **capture_handle);
    (*capture_handle)->frame = g_next_capture++;
    g_live++;
    return K4A_WAIT_RESULT_SUCCEEDED;
}

void k4a_capture_release(k4a_capture_t capture_handle) {
    logf_("k4a_capture_release");
    if (capture_handle) { free(capture_handle); g_live--; }
}

/* ------------------------------------------------------------------ k4abt.h */

k4a_result_t k4abt_tracker_create(const k4a_calibration_t *sensor_calibration, k4abt_tracker_configuration_t config,
                                  k4abt_tracker_t *tracker_handle) {
    logf_("k4abt_tracker_create sensor_orientation=%d processing_mode=%d gpu_device_id=%d model_path=%s "
          "calibration.depth_mode=%d calibration.depth_width=%d",
          config.sensor_orientation, config.processing_mode, config.gpu_device_id,
          config.model_path ? config.model_path : "(null)", sensor_calibration ? sensor_calibration->depth_mode : -1,
          sensor_calibration ? sensor_calibration->depth_camera_calibration.resolution_width : -1);
    if (!sensor_calibration || !tracker_handle || fail_is("tracker_create")) return K4A_RESULT_FAILED;
    /* the calibration must arrive intact: its trailing fields sit at offset 1024 */
    if (sensor_calibration->depth_mode != g_started_depth_mode
        || sensor_calibration->depth_camera_calibration.resolution_width != 640)
        return K4A_RESULT_FAILED;
    *tracker_handle = calloc(1, sizeof **tracker_handle);
    g_live++;
    return K4A_RESULT_SUCCEEDED;
}

void k4abt_tracker_destroy(k4abt_tracker_t tracker_handle) {
    logf_("k4abt_tracker_destroy");
    if (tracker_handle) { free(tracker_handle); g_live--; }
}

void k4abt_tracker_shutdown(k4abt_tracker_t tracker_handle) {
    logf_("k4abt_tracker_shutdown");
    if (tracker_handle) tracker_handle->shut = 1;
}

k4a_wait_result_t k4abt_tracker_enqueue_capture(k4abt_tracker_t t, k4a_capture_t capture, int32_t timeout_in_ms) {
    logf_("k4abt_tracker_enqueue_capture timeout=%d", timeout_in_ms);
    if (!t || !capture || t->shut) return K4A_WAIT_RESULT_FAILED;
    if (t->tail - t->head >= 8) return K4A_WAIT_RESULT_TIMEOUT;
    t->queue[t->tail++ % 8] = capture->frame;
    return K4A_WAIT_RESULT_SUCCEEDED;
}

k4a_wait_result_t k4abt_tracker_pop_result(k4abt_tracker_t t, k4abt_frame_t *body_frame_handle, int32_t timeout_in_ms) {
    logf_("k4abt_tracker_pop_result timeout=%d", timeout_in_ms);
    if (!t || !body_frame_handle || fail_is("pop_failed")) return K4A_WAIT_RESULT_FAILED;
    if (t->head == t->tail) {
        if (t->shut) return K4A_WAIT_RESULT_FAILED;
        wait_ms(timeout_in_ms);
        return K4A_WAIT_RESULT_TIMEOUT;
    }
    *body_frame_handle = calloc(1, sizeof **body_frame_handle);
    (*body_frame_handle)->frame = t->queue[t->head++ % 8];
    g_live++;
    return K4A_WAIT_RESULT_SUCCEEDED;
}

void k4abt_frame_release(k4abt_frame_t body_frame_handle) {
    logf_("k4abt_frame_release");
    if (body_frame_handle) { free(body_frame_handle); g_live--; }
}

uint32_t k4abt_frame_get_num_bodies(k4abt_frame_t f) {
    logf_("k4abt_frame_get_num_bodies");
    return f ? (uint32_t)g_frames[f->frame].nbodies : 0;
}

k4a_result_t k4abt_frame_get_body_skeleton(k4abt_frame_t f, uint32_t index, k4abt_skeleton_t *skeleton) {
    logf_("k4abt_frame_get_body_skeleton index=%u", index);
    if (!f || !skeleton || index >= (uint32_t)g_frames[f->frame].nbodies) return K4A_RESULT_FAILED;
    *skeleton = g_frames[f->frame].skeletons[index];
    return K4A_RESULT_SUCCEEDED;
}

uint32_t k4abt_frame_get_body_id(k4abt_frame_t f, uint32_t index) {
    logf_("k4abt_frame_get_body_id index=%u", index);
    if (!f || index >= (uint32_t)g_frames[f->frame].nbodies) return 0xFFFFFFFFu; /* K4ABT_INVALID_BODY_ID */
    return g_frames[f->frame].ids[index];
}

uint64_t k4abt_frame_get_device_timestamp_usec(k4abt_frame_t f) {
    logf_("k4abt_frame_get_device_timestamp_usec");
    return f ? g_frames[f->frame].usec : 0;
}

/* ------------------------------------------------------------------ test hooks (not in the SDK) */

long standin_live_objects(void) { return g_live; }
void standin_reset(void) {
    free(g_frames);
    g_frames = NULL;
    g_frame_count = -1;
    g_loaded = g_next_capture = g_capture_calls = 0;
    g_started_depth_mode = -1;
}

#define O(T, N, f) if (strcmp(type, N) == 0 && strcmp(field, #f) == 0) return (long)offsetof(T, f);
#define S(T, N) if (strcmp(type, N) == 0 && strcmp(field, "sizeof") == 0) return (long)sizeof(T);
long standin_offsetof(const char *type, const char *field) {
    S(k4a_device_configuration_t, "k4a_device_configuration_t") S(k4a_calibration_t, "k4a_calibration_t")
    S(k4a_calibration_camera_t, "k4a_calibration_camera_t") S(k4a_calibration_extrinsics_t, "k4a_calibration_extrinsics_t")
    S(k4a_calibration_intrinsics_t, "k4a_calibration_intrinsics_t") S(k4abt_joint_t, "k4abt_joint_t")
    S(k4abt_skeleton_t, "k4abt_skeleton_t") S(k4abt_tracker_configuration_t, "k4abt_tracker_configuration_t")
    O(k4a_device_configuration_t, "k4a_device_configuration_t", color_format)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", color_resolution)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", depth_mode)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", camera_fps)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", synchronized_images_only)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", depth_delay_off_color_usec)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", wired_sync_mode)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", subordinate_delay_off_master_usec)
    O(k4a_device_configuration_t, "k4a_device_configuration_t", disable_streaming_indicator)
    O(k4a_calibration_t, "k4a_calibration_t", depth_camera_calibration)
    O(k4a_calibration_t, "k4a_calibration_t", color_camera_calibration)
    O(k4a_calibration_t, "k4a_calibration_t", extrinsics)
    O(k4a_calibration_t, "k4a_calibration_t", depth_mode)
    O(k4a_calibration_t, "k4a_calibration_t", color_resolution)
    O(k4a_calibration_camera_t, "k4a_calibration_camera_t", extrinsics)
    O(k4a_calibration_camera_t, "k4a_calibration_camera_t", intrinsics)
    O(k4a_calibration_camera_t, "k4a_calibration_camera_t", resolution_width)
    O(k4a_calibration_camera_t, "k4a_calibration_camera_t", resolution_height)
    O(k4a_calibration_camera_t, "k4a_calibration_camera_t", metric_radius)
    O(k4a_calibration_intrinsics_t, "k4a_calibration_intrinsics_t", type)
    O(k4a_calibration_intrinsics_t, "k4a_calibration_intrinsics_t", parameter_count)
    O(k4a_calibration_intrinsics_t, "k4a_calibration_intrinsics_t", parameters)
    O(k4a_calibration_extrinsics_t, "k4a_calibration_extrinsics_t", rotation)
    O(k4a_calibration_extrinsics_t, "k4a_calibration_extrinsics_t", translation)
    O(k4abt_joint_t, "k4abt_joint_t", position) O(k4abt_joint_t, "k4abt_joint_t", orientation)
    O(k4abt_joint_t, "k4abt_joint_t", confidence_level)
    O(k4abt_skeleton_t, "k4abt_skeleton_t", joints)
    O(k4abt_tracker_configuration_t, "k4abt_tracker_configuration_t", sensor_orientation)
    O(k4abt_tracker_configuration_t, "k4abt_tracker_configuration_t", processing_mode)
    O(k4abt_tracker_configuration_t, "k4abt_tracker_configuration_t", gpu_device_id)
    O(k4abt_tracker_configuration_t, "k4abt_tracker_configuration_t", model_path)
    return -1;
}
