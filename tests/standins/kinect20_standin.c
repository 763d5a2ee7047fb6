/* A stand-in for Kinect20.dll (Kinect for Windows SDK 2.0) that the tests compile with gcc.
 *
 * It exports GetDefaultKinectSensor and hands out COM objects whose vtables have the
 * same slot order and whose structs have the same layout as the SDK's Kinect.h
 * (the MIDL-generated header of SDK 2.0, "C style interface" section, file stamp
 * "Sun Oct 19 12:54:08 2014"). The vtable structs below are transcribed from that
 * header slot by slot; static_asserts pin the slot indices and struct offsets that
 * the Python binding (kinect_retarget/reader/sources/kinect2.py) uses, and
 * standin_vtable_index()/standin_offsetof() let the tests compare the two.
 *
 * Frames come from a text file written by the tests from a real recorded take
 * (env KINECT20_STANDIN_FRAMES). Failure injection: env KINECT20_STANDIN_FAIL =
 *   GetDefaultKinectSensor  -> that call returns E_FAIL
 *   no_sensor               -> S_OK with a NULL sensor
 *   Open / get_BodyFrameSource / OpenReader -> that call returns E_FAIL
 *   unavailable             -> AcquireLatestFrame always returns E_PENDING
 *   AcquireLatestFrame:N    -> E_FAIL after N frames were served
 *   GetAndRefreshBodyData:N -> E_FAIL from frame N on, after the body slots were filled
 * Every call is appended to env KINECT20_STANDIN_LOG (one method name a line);
 * a slot the binding should never call logs "UNEXPECTED ..." and returns E_NOTIMPL.
 *
 * Frame file:  line 1 "kinect20-standin 1", line 2 the frame count, then per frame
 *   F <RelativeTime in 100 ns> <floor a b c d> <body count>
 *   per body: B <slot 0-5> <TrackingId> <HandLeftState> <HandRightState> <ClippedEdges>
 *             then 25 lines: X Y Z TrackingState qx qy qz qw
 */
#include <assert.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define STDMETHODCALLTYPE /* the stand-in uses the platform's C convention (cdecl) */

typedef int32_t HRESULT;
typedef uint32_t ULONG; /* ULONG is 32-bit on Windows, also on Win64 */
typedef uint32_t DWORD;
typedef uint32_t UINT;
typedef uint64_t UINT64;
typedef int32_t INT32;
typedef int64_t INT64;
typedef unsigned char BOOLEAN;
typedef intptr_t WAITABLE_HANDLE; /* typedef INT_PTR WAITABLE_HANDLE */
typedef INT64 TIMESPAN;           /* typedef INT64 TIMESPAN */
typedef uint16_t WCHAR;
typedef int JointType, TrackingState, HandState, TrackingConfidence, DetectionResult;

#define S_OK ((HRESULT)0)
#define E_NOTIMPL ((HRESULT)0x80004001u)
#define E_POINTER ((HRESULT)0x80004003u)
#define E_FAIL ((HRESULT)0x80004005u)
#define E_PENDING ((HRESULT)0x8000000Au)
#define E_INVALIDARG ((HRESULT)0x80070057u)

#define BODY_COUNT 6
#define JointType_Count 25

/* Kinect.h: typedef struct _Vector4 { float x; float y; float z; float w; } Vector4; */
typedef struct _Vector4 { float x, y, z, w; } Vector4;
/* Kinect.h: typedef struct _CameraSpacePoint { float X; float Y; float Z; } CameraSpacePoint; */
typedef struct _CameraSpacePoint { float X, Y, Z; } CameraSpacePoint;
/* Kinect.h: typedef struct _Joint { JointType JointType; CameraSpacePoint Position; TrackingState TrackingState; } */
typedef struct _Joint { JointType JointType; CameraSpacePoint Position; TrackingState TrackingState; } Joint;
/* Kinect.h: typedef struct _JointOrientation { JointType JointType; Vector4 Orientation; } */
typedef struct _JointOrientation { JointType JointType; Vector4 Orientation; } JointOrientation;
typedef struct _PointF { float X, Y; } PointF;

static_assert(sizeof(Vector4) == 16, "Vector4 is 4 floats");
static_assert(sizeof(CameraSpacePoint) == 12, "CameraSpacePoint is 3 floats");
static_assert(sizeof(Joint) == 20, "Joint: enum, 3 floats, enum");
static_assert(offsetof(Joint, Position) == 4, "Joint.Position offset");
static_assert(offsetof(Joint, TrackingState) == 16, "Joint.TrackingState offset");
static_assert(sizeof(JointOrientation) == 20, "JointOrientation: enum, Vector4");
static_assert(offsetof(JointOrientation, Orientation) == 4, "JointOrientation.Orientation offset");
static_assert(sizeof(TIMESPAN) == 8, "TIMESPAN is INT64");

typedef struct IKinectSensor IKinectSensor;
typedef struct IBodyFrameSource IBodyFrameSource;
typedef struct IBodyFrameReader IBodyFrameReader;
typedef struct IBodyFrame IBodyFrame;
typedef struct IBody IBody;
typedef void *ANY; /* interfaces the stand-in never implements */

/* Kinect.h, typedef struct IKinectSensorVtbl: slots in header order. */
typedef struct IKinectSensorVtbl {
    HRESULT (STDMETHODCALLTYPE *QueryInterface)(IKinectSensor *This, const void *riid, void **ppvObject);
    ULONG (STDMETHODCALLTYPE *AddRef)(IKinectSensor *This);
    ULONG (STDMETHODCALLTYPE *Release)(IKinectSensor *This);
    HRESULT (STDMETHODCALLTYPE *SubscribeIsAvailableChanged)(IKinectSensor *This, WAITABLE_HANDLE *waitableHandle);
    HRESULT (STDMETHODCALLTYPE *UnsubscribeIsAvailableChanged)(IKinectSensor *This, WAITABLE_HANDLE waitableHandle);
    HRESULT (STDMETHODCALLTYPE *GetIsAvailableChangedEventData)(IKinectSensor *This, WAITABLE_HANDLE h, ANY *eventData);
    HRESULT (STDMETHODCALLTYPE *Open)(IKinectSensor *This);
    HRESULT (STDMETHODCALLTYPE *Close)(IKinectSensor *This);
    HRESULT (STDMETHODCALLTYPE *get_IsOpen)(IKinectSensor *This, BOOLEAN *isOpen);
    HRESULT (STDMETHODCALLTYPE *get_IsAvailable)(IKinectSensor *This, BOOLEAN *isAvailable);
    HRESULT (STDMETHODCALLTYPE *get_ColorFrameSource)(IKinectSensor *This, ANY *colorFrameSource);
    HRESULT (STDMETHODCALLTYPE *get_DepthFrameSource)(IKinectSensor *This, ANY *depthFrameSource);
    HRESULT (STDMETHODCALLTYPE *get_BodyFrameSource)(IKinectSensor *This, IBodyFrameSource **bodyFrameSource);
    HRESULT (STDMETHODCALLTYPE *get_BodyIndexFrameSource)(IKinectSensor *This, ANY *bodyIndexFrameSource);
    HRESULT (STDMETHODCALLTYPE *get_InfraredFrameSource)(IKinectSensor *This, ANY *infraredFrameSource);
    HRESULT (STDMETHODCALLTYPE *get_LongExposureInfraredFrameSource)(IKinectSensor *This, ANY *src);
    HRESULT (STDMETHODCALLTYPE *get_AudioSource)(IKinectSensor *This, ANY *audioSource);
    HRESULT (STDMETHODCALLTYPE *OpenMultiSourceFrameReader)(IKinectSensor *This, DWORD types, ANY *reader);
    HRESULT (STDMETHODCALLTYPE *get_CoordinateMapper)(IKinectSensor *This, ANY *coordinateMapper);
    HRESULT (STDMETHODCALLTYPE *get_UniqueKinectId)(IKinectSensor *This, UINT bufferSize, WCHAR *uniqueKinectId);
    HRESULT (STDMETHODCALLTYPE *get_KinectCapabilities)(IKinectSensor *This, DWORD *capabilities);
} IKinectSensorVtbl;

/* Kinect.h, typedef struct IBodyFrameSourceVtbl. */
typedef struct IBodyFrameSourceVtbl {
    HRESULT (STDMETHODCALLTYPE *QueryInterface)(IBodyFrameSource *This, const void *riid, void **ppvObject);
    ULONG (STDMETHODCALLTYPE *AddRef)(IBodyFrameSource *This);
    ULONG (STDMETHODCALLTYPE *Release)(IBodyFrameSource *This);
    HRESULT (STDMETHODCALLTYPE *SubscribeFrameCaptured)(IBodyFrameSource *This, WAITABLE_HANDLE *waitableHandle);
    HRESULT (STDMETHODCALLTYPE *UnsubscribeFrameCaptured)(IBodyFrameSource *This, WAITABLE_HANDLE waitableHandle);
    HRESULT (STDMETHODCALLTYPE *GetFrameCapturedEventData)(IBodyFrameSource *This, WAITABLE_HANDLE h, ANY *eventData);
    HRESULT (STDMETHODCALLTYPE *get_IsActive)(IBodyFrameSource *This, BOOLEAN *isActive);
    HRESULT (STDMETHODCALLTYPE *get_BodyCount)(IBodyFrameSource *This, INT32 *bodyCount);
    HRESULT (STDMETHODCALLTYPE *OpenReader)(IBodyFrameSource *This, IBodyFrameReader **reader);
    HRESULT (STDMETHODCALLTYPE *get_KinectSensor)(IBodyFrameSource *This, IKinectSensor **sensor);
    HRESULT (STDMETHODCALLTYPE *OverrideHandTracking)(IBodyFrameSource *This, UINT64 trackingId);
    HRESULT (STDMETHODCALLTYPE *OverrideAndReplaceHandTracking)(IBodyFrameSource *This, UINT64 oldId, UINT64 newId);
} IBodyFrameSourceVtbl;

/* Kinect.h, typedef struct IBodyFrameReaderVtbl. */
typedef struct IBodyFrameReaderVtbl {
    HRESULT (STDMETHODCALLTYPE *QueryInterface)(IBodyFrameReader *This, const void *riid, void **ppvObject);
    ULONG (STDMETHODCALLTYPE *AddRef)(IBodyFrameReader *This);
    ULONG (STDMETHODCALLTYPE *Release)(IBodyFrameReader *This);
    HRESULT (STDMETHODCALLTYPE *SubscribeFrameArrived)(IBodyFrameReader *This, WAITABLE_HANDLE *waitableHandle);
    HRESULT (STDMETHODCALLTYPE *UnsubscribeFrameArrived)(IBodyFrameReader *This, WAITABLE_HANDLE waitableHandle);
    HRESULT (STDMETHODCALLTYPE *GetFrameArrivedEventData)(IBodyFrameReader *This, WAITABLE_HANDLE h, ANY *eventData);
    HRESULT (STDMETHODCALLTYPE *AcquireLatestFrame)(IBodyFrameReader *This, IBodyFrame **bodyFrame);
    HRESULT (STDMETHODCALLTYPE *get_IsPaused)(IBodyFrameReader *This, BOOLEAN *isPaused);
    HRESULT (STDMETHODCALLTYPE *put_IsPaused)(IBodyFrameReader *This, BOOLEAN isPaused);
    HRESULT (STDMETHODCALLTYPE *get_BodyFrameSource)(IBodyFrameReader *This, IBodyFrameSource **bodyFrameSource);
} IBodyFrameReaderVtbl;

/* Kinect.h, typedef struct IBodyFrameVtbl. */
typedef struct IBodyFrameVtbl {
    HRESULT (STDMETHODCALLTYPE *QueryInterface)(IBodyFrame *This, const void *riid, void **ppvObject);
    ULONG (STDMETHODCALLTYPE *AddRef)(IBodyFrame *This);
    ULONG (STDMETHODCALLTYPE *Release)(IBodyFrame *This);
    HRESULT (STDMETHODCALLTYPE *GetAndRefreshBodyData)(IBodyFrame *This, UINT capacity, IBody **bodies);
    HRESULT (STDMETHODCALLTYPE *get_FloorClipPlane)(IBodyFrame *This, Vector4 *floorClipPlane);
    HRESULT (STDMETHODCALLTYPE *get_RelativeTime)(IBodyFrame *This, TIMESPAN *relativeTime);
    HRESULT (STDMETHODCALLTYPE *get_BodyFrameSource)(IBodyFrame *This, IBodyFrameSource **bodyFrameSource);
} IBodyFrameVtbl;

/* Kinect.h, typedef struct IBodyVtbl. */
typedef struct IBodyVtbl {
    HRESULT (STDMETHODCALLTYPE *QueryInterface)(IBody *This, const void *riid, void **ppvObject);
    ULONG (STDMETHODCALLTYPE *AddRef)(IBody *This);
    ULONG (STDMETHODCALLTYPE *Release)(IBody *This);
    HRESULT (STDMETHODCALLTYPE *GetJoints)(IBody *This, UINT capacity, Joint *joints);
    HRESULT (STDMETHODCALLTYPE *GetJointOrientations)(IBody *This, UINT capacity, JointOrientation *jointOrientations);
    HRESULT (STDMETHODCALLTYPE *get_Engaged)(IBody *This, DetectionResult *detectionResult);
    HRESULT (STDMETHODCALLTYPE *GetExpressionDetectionResults)(IBody *This, UINT capacity, DetectionResult *r);
    HRESULT (STDMETHODCALLTYPE *GetActivityDetectionResults)(IBody *This, UINT capacity, DetectionResult *r);
    HRESULT (STDMETHODCALLTYPE *GetAppearanceDetectionResults)(IBody *This, UINT capacity, DetectionResult *r);
    HRESULT (STDMETHODCALLTYPE *get_HandLeftState)(IBody *This, HandState *handState);
    HRESULT (STDMETHODCALLTYPE *get_HandLeftConfidence)(IBody *This, TrackingConfidence *confidence);
    HRESULT (STDMETHODCALLTYPE *get_HandRightState)(IBody *This, HandState *handState);
    HRESULT (STDMETHODCALLTYPE *get_HandRightConfidence)(IBody *This, TrackingConfidence *confidence);
    HRESULT (STDMETHODCALLTYPE *get_ClippedEdges)(IBody *This, DWORD *clippedEdges);
    HRESULT (STDMETHODCALLTYPE *get_TrackingId)(IBody *This, UINT64 *trackingId);
    HRESULT (STDMETHODCALLTYPE *get_IsTracked)(IBody *This, BOOLEAN *tracked);
    HRESULT (STDMETHODCALLTYPE *get_IsRestricted)(IBody *This, BOOLEAN *isRestricted);
    HRESULT (STDMETHODCALLTYPE *get_Lean)(IBody *This, PointF *amount);
    HRESULT (STDMETHODCALLTYPE *get_LeanTrackingState)(IBody *This, TrackingState *trackingState);
} IBodyVtbl;

#define SLOT(T, m) (offsetof(T, m) / sizeof(void *))
/* The slot indices the Python binding calls (kinect2.py, VTABLE). */
static_assert(SLOT(IKinectSensorVtbl, Release) == 2, "IUnknown::Release is slot 2");
static_assert(SLOT(IKinectSensorVtbl, Open) == 6, "IKinectSensor::Open");
static_assert(SLOT(IKinectSensorVtbl, Close) == 7, "IKinectSensor::Close");
static_assert(SLOT(IKinectSensorVtbl, get_BodyFrameSource) == 12, "IKinectSensor::get_BodyFrameSource");
static_assert(SLOT(IKinectSensorVtbl, get_KinectCapabilities) == 20, "IKinectSensor has 21 slots");
static_assert(SLOT(IBodyFrameSourceVtbl, OpenReader) == 8, "IBodyFrameSource::OpenReader");
static_assert(SLOT(IBodyFrameReaderVtbl, AcquireLatestFrame) == 6, "IBodyFrameReader::AcquireLatestFrame");
static_assert(SLOT(IBodyFrameVtbl, GetAndRefreshBodyData) == 3, "IBodyFrame::GetAndRefreshBodyData");
static_assert(SLOT(IBodyFrameVtbl, get_FloorClipPlane) == 4, "IBodyFrame::get_FloorClipPlane");
static_assert(SLOT(IBodyFrameVtbl, get_RelativeTime) == 5, "IBodyFrame::get_RelativeTime");
static_assert(SLOT(IBodyVtbl, GetJoints) == 3, "IBody::GetJoints");
static_assert(SLOT(IBodyVtbl, GetJointOrientations) == 4, "IBody::GetJointOrientations");
static_assert(SLOT(IBodyVtbl, get_HandLeftState) == 9, "IBody::get_HandLeftState");
static_assert(SLOT(IBodyVtbl, get_HandRightState) == 11, "IBody::get_HandRightState");
static_assert(SLOT(IBodyVtbl, get_ClippedEdges) == 13, "IBody::get_ClippedEdges");
static_assert(SLOT(IBodyVtbl, get_TrackingId) == 14, "IBody::get_TrackingId");
static_assert(SLOT(IBodyVtbl, get_IsTracked) == 15, "IBody::get_IsTracked");

struct IKinectSensor { const IKinectSensorVtbl *lpVtbl; ULONG refs; int open; };
struct IBodyFrameSource { const IBodyFrameSourceVtbl *lpVtbl; ULONG refs; };
struct IBodyFrameReader { const IBodyFrameReaderVtbl *lpVtbl; ULONG refs; };

typedef struct {
    UINT64 tracking_id;
    int hand_left, hand_right;
    DWORD clipped;
    Joint joints[JointType_Count];
    JointOrientation orientations[JointType_Count];
} BodyRecord;

typedef struct {
    TIMESPAN time;
    Vector4 floor;
    int tracked[BODY_COUNT];
    BodyRecord bodies[BODY_COUNT];
} FrameRecord;

struct IBodyFrame { const IBodyFrameVtbl *lpVtbl; ULONG refs; const FrameRecord *rec; };
struct IBody { const IBodyVtbl *lpVtbl; ULONG refs; int tracked; BodyRecord data; };

/* ------------------------------------------------------------------ state */

static FrameRecord *g_frames;
static int g_frame_count, g_next_frame, g_loaded;
static long g_live; /* COM objects alive (created minus fully released) */

static void standin_log(const char *what) {
    const char *path = getenv("KINECT20_STANDIN_LOG");
    if (!path) return;
    FILE *f = fopen(path, "a");
    if (!f) return;
    fprintf(f, "%s\n", what);
    fclose(f);
}

static int fail_is(const char *what) {
    const char *f = getenv("KINECT20_STANDIN_FAIL");
    return f && strcmp(f, what) == 0;
}

static int fail_after(const char *what) { /* "What:N" -> N, else -1 */
    const char *f = getenv("KINECT20_STANDIN_FAIL");
    size_t n = strlen(what);
    if (!f || strncmp(f, what, n) != 0 || f[n] != ':') return -1;
    return atoi(f + n + 1);
}

static int load_frames(void) {
    if (g_loaded) return g_frame_count >= 0;
    g_loaded = 1;
    const char *path = getenv("KINECT20_STANDIN_FRAMES");
    FILE *f = path ? fopen(path, "r") : NULL;
    char magic[64];
    int version = 0;
    g_frame_count = -1;
    if (!f) return 0;
    if (fscanf(f, "%63s %d %d", magic, &version, &g_frame_count) != 3 || strcmp(magic, "kinect20-standin") != 0
        || version != 1 || g_frame_count < 0) {
        fclose(f);
        g_frame_count = -1;
        return 0;
    }
    g_frames = calloc((size_t)g_frame_count + 1, sizeof(FrameRecord));
    for (int i = 0; i < g_frame_count; i++) {
        FrameRecord *r = &g_frames[i];
        long long t;
        int nb;
        if (fscanf(f, " F %lld %f %f %f %f %d", &t, &r->floor.x, &r->floor.y, &r->floor.z, &r->floor.w, &nb) != 6)
            goto bad;
        r->time = t;
        for (int b = 0; b < nb; b++) {
            int slot, hl, hr;
            unsigned long long id;
            unsigned clip;
            if (fscanf(f, " B %d %llu %d %d %u", &slot, &id, &hl, &hr, &clip) != 5 || slot < 0 || slot >= BODY_COUNT)
                goto bad;
            BodyRecord *br = &r->bodies[slot];
            r->tracked[slot] = 1;
            br->tracking_id = id;
            br->hand_left = hl;
            br->hand_right = hr;
            br->clipped = clip;
            for (int j = 0; j < JointType_Count; j++) {
                Joint *jt = &br->joints[j];
                JointOrientation *jo = &br->orientations[j];
                jt->JointType = jo->JointType = j;
                if (fscanf(f, "%f %f %f %d %f %f %f %f", &jt->Position.X, &jt->Position.Y, &jt->Position.Z,
                           &jt->TrackingState, &jo->Orientation.x, &jo->Orientation.y, &jo->Orientation.z,
                           &jo->Orientation.w) != 8)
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

/* ------------------------------------------------------------------ slots the binding must not call */

#define UNEXPECTED(name) \
    static HRESULT unexpected_##name(void) { standin_log("UNEXPECTED " #name); return E_NOTIMPL; }
UNEXPECTED(QueryInterface)
UNEXPECTED(AddRef)
UNEXPECTED(SubscribeIsAvailableChanged)
UNEXPECTED(UnsubscribeIsAvailableChanged)
UNEXPECTED(GetIsAvailableChangedEventData)
UNEXPECTED(get_IsOpen)
UNEXPECTED(get_ColorFrameSource)
UNEXPECTED(get_DepthFrameSource)
UNEXPECTED(get_BodyIndexFrameSource)
UNEXPECTED(get_InfraredFrameSource)
UNEXPECTED(get_LongExposureInfraredFrameSource)
UNEXPECTED(get_AudioSource)
UNEXPECTED(OpenMultiSourceFrameReader)
UNEXPECTED(get_CoordinateMapper)
UNEXPECTED(get_UniqueKinectId)
UNEXPECTED(get_KinectCapabilities)
UNEXPECTED(SubscribeFrameCaptured)
UNEXPECTED(UnsubscribeFrameCaptured)
UNEXPECTED(GetFrameCapturedEventData)
UNEXPECTED(get_IsActive)
UNEXPECTED(get_BodyCount)
UNEXPECTED(get_KinectSensor)
UNEXPECTED(OverrideHandTracking)
UNEXPECTED(OverrideAndReplaceHandTracking)
UNEXPECTED(SubscribeFrameArrived)
UNEXPECTED(UnsubscribeFrameArrived)
UNEXPECTED(GetFrameArrivedEventData)
UNEXPECTED(get_IsPaused)
UNEXPECTED(put_IsPaused)
UNEXPECTED(get_BodyFrameSource)
UNEXPECTED(get_Engaged)
UNEXPECTED(GetExpressionDetectionResults)
UNEXPECTED(GetActivityDetectionResults)
UNEXPECTED(GetAppearanceDetectionResults)
UNEXPECTED(get_HandLeftConfidence)
UNEXPECTED(get_HandRightConfidence)
UNEXPECTED(get_IsRestricted)
UNEXPECTED(get_Lean)
UNEXPECTED(get_LeanTrackingState)
#define U(name) ((void *)unexpected_##name)

/* ------------------------------------------------------------------ IKinectSensor */

static ULONG sensor_release(IKinectSensor *s) {
    standin_log("IKinectSensor::Release");
    if (--s->refs == 0) { free(s); g_live--; return 0; }
    return s->refs;
}
static HRESULT sensor_get_is_available(IKinectSensor *s, BOOLEAN *available) {
    standin_log("IKinectSensor::get_IsAvailable");
    if (!available) return E_POINTER;
    *available = !fail_is("unavailable") && s->open;
    return S_OK;
}
static HRESULT sensor_open(IKinectSensor *s) {
    standin_log("IKinectSensor::Open");
    if (fail_is("Open")) return E_FAIL;
    s->open = 1;
    return S_OK;
}
static HRESULT sensor_close(IKinectSensor *s) {
    standin_log("IKinectSensor::Close");
    s->open = 0;
    return S_OK;
}

static const IBodyFrameSourceVtbl source_vtbl;
static HRESULT sensor_get_body_frame_source(IKinectSensor *s, IBodyFrameSource **out) {
    standin_log("IKinectSensor::get_BodyFrameSource");
    if (!out) return E_POINTER;
    *out = NULL;
    if (fail_is("get_BodyFrameSource") || !s->open) return E_FAIL;
    IBodyFrameSource *src = calloc(1, sizeof *src);
    src->lpVtbl = &source_vtbl;
    src->refs = 1;
    g_live++;
    *out = src;
    return S_OK;
}

static const IKinectSensorVtbl sensor_vtbl = {
    U(QueryInterface), U(AddRef), sensor_release,
    U(SubscribeIsAvailableChanged), U(UnsubscribeIsAvailableChanged), U(GetIsAvailableChangedEventData),
    sensor_open, sensor_close, U(get_IsOpen), sensor_get_is_available,
    U(get_ColorFrameSource), U(get_DepthFrameSource), sensor_get_body_frame_source,
    U(get_BodyIndexFrameSource), U(get_InfraredFrameSource), U(get_LongExposureInfraredFrameSource),
    U(get_AudioSource), U(OpenMultiSourceFrameReader), U(get_CoordinateMapper), U(get_UniqueKinectId),
    U(get_KinectCapabilities),
};

/* ------------------------------------------------------------------ IBodyFrameSource */

static ULONG source_release(IBodyFrameSource *s) {
    standin_log("IBodyFrameSource::Release");
    if (--s->refs == 0) { free(s); g_live--; return 0; }
    return s->refs;
}
static const IBodyFrameReaderVtbl reader_vtbl;
static HRESULT source_open_reader(IBodyFrameSource *s, IBodyFrameReader **out) {
    (void)s;
    standin_log("IBodyFrameSource::OpenReader");
    if (!out) return E_POINTER;
    *out = NULL;
    if (fail_is("OpenReader")) return E_FAIL;
    IBodyFrameReader *r = calloc(1, sizeof *r);
    r->lpVtbl = &reader_vtbl;
    r->refs = 1;
    g_live++;
    *out = r;
    return S_OK;
}
static const IBodyFrameSourceVtbl source_vtbl = {
    U(QueryInterface), U(AddRef), source_release,
    U(SubscribeFrameCaptured), U(UnsubscribeFrameCaptured), U(GetFrameCapturedEventData),
    U(get_IsActive), U(get_BodyCount), source_open_reader, U(get_KinectSensor),
    U(OverrideHandTracking), U(OverrideAndReplaceHandTracking),
};

/* ------------------------------------------------------------------ IBodyFrameReader */

static ULONG reader_release(IBodyFrameReader *r) {
    standin_log("IBodyFrameReader::Release");
    if (--r->refs == 0) { free(r); g_live--; return 0; }
    return r->refs;
}
static const IBodyFrameVtbl frame_vtbl;
static HRESULT reader_acquire_latest_frame(IBodyFrameReader *r, IBodyFrame **out) {
    (void)r;
    standin_log("IBodyFrameReader::AcquireLatestFrame");
    if (!out) return E_POINTER;
    *out = NULL;
    if (!load_frames()) return E_FAIL;
    int limit = fail_after("AcquireLatestFrame");
    if (limit >= 0 && g_next_frame >= limit) return E_FAIL;
    if (fail_is("unavailable") || g_next_frame >= g_frame_count) return E_PENDING;
    IBodyFrame *f = calloc(1, sizeof *f);
    f->lpVtbl = &frame_vtbl;
    f->refs = 1;
    f->rec = &g_frames[g_next_frame++];
    g_live++;
    *out = f;
    return S_OK;
}
static const IBodyFrameReaderVtbl reader_vtbl = {
    U(QueryInterface), U(AddRef), reader_release,
    U(SubscribeFrameArrived), U(UnsubscribeFrameArrived), U(GetFrameArrivedEventData),
    reader_acquire_latest_frame, U(get_IsPaused), U(put_IsPaused), U(get_BodyFrameSource),
};

/* ------------------------------------------------------------------ IBodyFrame */

static const IBodyVtbl body_vtbl;
static ULONG frame_release(IBodyFrame *f) {
    standin_log("IBodyFrame::Release");
    if (--f->refs == 0) { free(f); g_live--; return 0; }
    return f->refs;
}
static HRESULT frame_get_and_refresh_body_data(IBodyFrame *f, UINT capacity, IBody **bodies) {
    standin_log("IBodyFrame::GetAndRefreshBodyData");
    if (!bodies) return E_POINTER;
    if (capacity != BODY_COUNT) return E_INVALIDARG; /* the SDK wants exactly BODY_COUNT */
    for (int i = 0; i < BODY_COUNT; i++) {
        IBody *b = bodies[i];
        if (!b) { /* an empty slot gets a new IBody the caller owns */
            b = calloc(1, sizeof *b);
            b->lpVtbl = &body_vtbl;
            b->refs = 1;
            g_live++;
            bodies[i] = b;
        } else if (b->lpVtbl != &body_vtbl) {
            return E_INVALIDARG;
        }
        b->tracked = f->rec->tracked[i];
        b->data = f->rec->bodies[i];
    }
    int limit = fail_after("GetAndRefreshBodyData");
    if (limit >= 0 && f->rec - g_frames >= limit) return E_FAIL; /* after filling the slots, as a worst case */
    return S_OK;
}
static HRESULT frame_get_floor_clip_plane(IBodyFrame *f, Vector4 *floor) {
    standin_log("IBodyFrame::get_FloorClipPlane");
    if (!floor) return E_POINTER;
    *floor = f->rec->floor;
    return S_OK;
}
static HRESULT frame_get_relative_time(IBodyFrame *f, TIMESPAN *t) {
    standin_log("IBodyFrame::get_RelativeTime");
    if (!t) return E_POINTER;
    *t = f->rec->time;
    return S_OK;
}
static const IBodyFrameVtbl frame_vtbl = {
    U(QueryInterface), U(AddRef), frame_release,
    frame_get_and_refresh_body_data, frame_get_floor_clip_plane, frame_get_relative_time, U(get_BodyFrameSource),
};

/* ------------------------------------------------------------------ IBody */

static ULONG body_release(IBody *b) {
    standin_log("IBody::Release");
    if (--b->refs == 0) { free(b); g_live--; return 0; }
    return b->refs;
}
static HRESULT body_get_joints(IBody *b, UINT capacity, Joint *joints) {
    standin_log("IBody::GetJoints");
    if (!joints) return E_POINTER;
    if (capacity != JointType_Count) return E_INVALIDARG;
    memcpy(joints, b->data.joints, sizeof b->data.joints);
    return S_OK;
}
static HRESULT body_get_joint_orientations(IBody *b, UINT capacity, JointOrientation *out) {
    standin_log("IBody::GetJointOrientations");
    if (!out) return E_POINTER;
    if (capacity != JointType_Count) return E_INVALIDARG;
    memcpy(out, b->data.orientations, sizeof b->data.orientations);
    return S_OK;
}
static HRESULT body_get_hand_left_state(IBody *b, HandState *s) {
    standin_log("IBody::get_HandLeftState");
    if (!s) return E_POINTER;
    *s = b->data.hand_left;
    return S_OK;
}
static HRESULT body_get_hand_right_state(IBody *b, HandState *s) {
    standin_log("IBody::get_HandRightState");
    if (!s) return E_POINTER;
    *s = b->data.hand_right;
    return S_OK;
}
static HRESULT body_get_clipped_edges(IBody *b, DWORD *edges) {
    standin_log("IBody::get_ClippedEdges");
    if (!edges) return E_POINTER;
    *edges = b->data.clipped;
    return S_OK;
}
static HRESULT body_get_tracking_id(IBody *b, UINT64 *id) {
    standin_log("IBody::get_TrackingId");
    if (!id) return E_POINTER;
    *id = b->data.tracking_id;
    return S_OK;
}
static HRESULT body_get_is_tracked(IBody *b, BOOLEAN *tracked) {
    standin_log("IBody::get_IsTracked");
    if (!tracked) return E_POINTER;
    *tracked = (BOOLEAN)b->tracked;
    return S_OK;
}
static const IBodyVtbl body_vtbl = {
    U(QueryInterface), U(AddRef), body_release,
    body_get_joints, body_get_joint_orientations, U(get_Engaged),
    U(GetExpressionDetectionResults), U(GetActivityDetectionResults), U(GetAppearanceDetectionResults),
    body_get_hand_left_state, U(get_HandLeftConfidence), body_get_hand_right_state, U(get_HandRightConfidence),
    body_get_clipped_edges, body_get_tracking_id, body_get_is_tracked, U(get_IsRestricted), U(get_Lean),
    U(get_LeanTrackingState),
};

/* ------------------------------------------------------------------ exports */

/* Kinect.h: HRESULT WINAPI GetDefaultKinectSensor(_COM_Outptr_ IKinectSensor** defaultKinectSensor); */
HRESULT GetDefaultKinectSensor(IKinectSensor **out) {
    standin_log("GetDefaultKinectSensor");
    if (!out) return E_POINTER;
    *out = NULL;
    if (fail_is("GetDefaultKinectSensor")) return E_FAIL;
    if (fail_is("no_sensor")) return S_OK;
    IKinectSensor *s = calloc(1, sizeof *s);
    s->lpVtbl = &sensor_vtbl;
    s->refs = 1;
    g_live++;
    *out = s;
    return S_OK;
}

/* Test hooks (not part of the SDK). */
long standin_live_objects(void) { return g_live; }
int standin_frames_served(void) { return g_next_frame; }
void standin_reset(void) {
    free(g_frames);
    g_frames = NULL;
    g_loaded = 0;
    g_frame_count = 0;
    g_next_frame = 0;
}

#define V(T, I, m) if (strcmp(iface, I) == 0 && strcmp(method, #m) == 0) return (int)SLOT(T, m);
int standin_vtable_index(const char *iface, const char *method) {
    V(IKinectSensorVtbl, "IKinectSensor", Release) V(IKinectSensorVtbl, "IKinectSensor", Open)
    V(IKinectSensorVtbl, "IKinectSensor", Close) V(IKinectSensorVtbl, "IKinectSensor", get_IsAvailable)
    V(IKinectSensorVtbl, "IKinectSensor", get_BodyFrameSource)
    V(IBodyFrameSourceVtbl, "IBodyFrameSource", Release) V(IBodyFrameSourceVtbl, "IBodyFrameSource", OpenReader)
    V(IBodyFrameReaderVtbl, "IBodyFrameReader", Release)
    V(IBodyFrameReaderVtbl, "IBodyFrameReader", AcquireLatestFrame)
    V(IBodyFrameVtbl, "IBodyFrame", Release) V(IBodyFrameVtbl, "IBodyFrame", GetAndRefreshBodyData)
    V(IBodyFrameVtbl, "IBodyFrame", get_FloorClipPlane) V(IBodyFrameVtbl, "IBodyFrame", get_RelativeTime)
    V(IBodyVtbl, "IBody", Release) V(IBodyVtbl, "IBody", GetJoints) V(IBodyVtbl, "IBody", GetJointOrientations)
    V(IBodyVtbl, "IBody", get_HandLeftState) V(IBodyVtbl, "IBody", get_HandRightState)
    V(IBodyVtbl, "IBody", get_ClippedEdges) V(IBodyVtbl, "IBody", get_TrackingId)
    V(IBodyVtbl, "IBody", get_IsTracked)
    return -1;
}

#define O(T, N, f) if (strcmp(type, N) == 0 && strcmp(field, #f) == 0) return (long)offsetof(T, f);
long standin_offsetof(const char *type, const char *field) {
    if (strcmp(field, "sizeof") == 0) {
        if (strcmp(type, "Joint") == 0) return (long)sizeof(Joint);
        if (strcmp(type, "JointOrientation") == 0) return (long)sizeof(JointOrientation);
        if (strcmp(type, "Vector4") == 0) return (long)sizeof(Vector4);
        if (strcmp(type, "CameraSpacePoint") == 0) return (long)sizeof(CameraSpacePoint);
    }
    O(Joint, "Joint", JointType) O(Joint, "Joint", Position) O(Joint, "Joint", TrackingState)
    O(JointOrientation, "JointOrientation", JointType) O(JointOrientation, "JointOrientation", Orientation)
    O(Vector4, "Vector4", x) O(Vector4, "Vector4", y) O(Vector4, "Vector4", z) O(Vector4, "Vector4", w)
    O(CameraSpacePoint, "CameraSpacePoint", X) O(CameraSpacePoint, "CameraSpacePoint", Y)
    O(CameraSpacePoint, "CameraSpacePoint", Z)
    return -1;
}
