/* A stand-in for Kinect10.dll (Kinect for Windows SDK 1.8) skeleton functions, compiled by the tests with gcc.
 *
 * Exports NuiInitialize, NuiSkeletonTrackingEnable, NuiSkeletonGetNextFrame and NuiShutdown
 * with NuiApi.h's prototypes and NuiSensor.h's NUI_SKELETON_FRAME / NUI_SKELETON_DATA layout
 * (Vector4 of four FLOATs, 20 skeleton positions, 6 skeletons per frame). Sizes are computed
 * from those declarations, not measured against the real DLL: see docs/DEVICES.md.
 *
 * Frames: env KINECT10_STANDIN_FRAMES, line 1 "kinect10-standin 1 <frame count>", then per frame
 *   F <liTimeStamp ms> <floor a b c d> <skeleton count>
 *   per skeleton: S <slot 0-5> <eTrackingState> <dwTrackingID> <dwQualityFlags>, then 20 lines  x y z state
 * Failure injection: env KINECT10_STANDIN_FAIL = NuiInitialize | NuiSkeletonTrackingEnable.
 * Calls are appended to env KINECT10_STANDIN_LOG.
 */
#include <assert.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef int32_t HRESULT;
typedef uint32_t DWORD;
typedef int64_t LARGE_INTEGER; /* a union whose QuadPart is LONGLONG: 8 bytes, 8-aligned */
typedef void *HANDLE;
#define S_OK ((HRESULT)0)
#define E_FAIL ((HRESULT)0x80004005u)
#define E_NUI_FRAME_NO_DATA ((HRESULT)0x83010001u)
#define E_NUI_DEVICE_NOT_CONNECTED ((HRESULT)0x8007048Fu)
#define NUI_INITIALIZE_FLAG_USES_SKELETON 0x00000008
#define NUI_SKELETON_COUNT 6
#define NUI_SKELETON_POSITION_COUNT 20

typedef struct _Vector4 { float x, y, z, w; } Vector4;
typedef struct _NUI_SKELETON_DATA {
    int eTrackingState;
    DWORD dwTrackingID;
    DWORD dwEnrollmentIndex;
    DWORD dwUserIndex;
    Vector4 Position;
    Vector4 SkeletonPositions[NUI_SKELETON_POSITION_COUNT];
    int eSkeletonPositionTrackingState[NUI_SKELETON_POSITION_COUNT];
    DWORD dwQualityFlags;
} NUI_SKELETON_DATA;
#pragma pack(push, 16)
typedef struct _NUI_SKELETON_FRAME {
    LARGE_INTEGER liTimeStamp;
    DWORD dwFrameNumber;
    DWORD dwFlags;
    Vector4 vFloorClipPlane;
    Vector4 vNormalToGravity;
    NUI_SKELETON_DATA SkeletonData[NUI_SKELETON_COUNT];
} NUI_SKELETON_FRAME;
#pragma pack(pop)

static_assert(sizeof(NUI_SKELETON_DATA) == 436, "NUI_SKELETON_DATA size");
static_assert(offsetof(NUI_SKELETON_DATA, SkeletonPositions) == 32, "SkeletonPositions offset");
static_assert(offsetof(NUI_SKELETON_DATA, eSkeletonPositionTrackingState) == 352, "tracking states offset");
static_assert(sizeof(NUI_SKELETON_FRAME) == 2664, "NUI_SKELETON_FRAME size");
static_assert(offsetof(NUI_SKELETON_FRAME, SkeletonData) == 48, "SkeletonData offset");

static NUI_SKELETON_FRAME *g_frames;
static int g_count = -1, g_next, g_initialized, g_enabled;

static void logf_(const char *what) {
    const char *path = getenv("KINECT10_STANDIN_LOG");
    FILE *f = path ? fopen(path, "a") : NULL;
    if (!f) return;
    fprintf(f, "%s\n", what);
    fclose(f);
}

static int fail_is(const char *what) {
    const char *f = getenv("KINECT10_STANDIN_FAIL");
    return f && strcmp(f, what) == 0;
}

static int load(void) {
    const char *path = getenv("KINECT10_STANDIN_FRAMES");
    FILE *f = path ? fopen(path, "r") : NULL;
    char magic[32];
    int version;
    if (!f) return 0;
    if (fscanf(f, "%31s %d %d", magic, &version, &g_count) != 3 || strcmp(magic, "kinect10-standin") || version != 1
        || g_count < 0)
        goto bad;
    g_frames = calloc((size_t)g_count + 1, sizeof *g_frames);
    for (int i = 0; i < g_count; i++) {
        NUI_SKELETON_FRAME *fr = &g_frames[i];
        long long ms;
        int n;
        Vector4 *p = &fr->vFloorClipPlane;
        if (fscanf(f, " F %lld %f %f %f %f %d", &ms, &p->x, &p->y, &p->z, &p->w, &n) != 6) goto bad;
        fr->liTimeStamp = ms;
        fr->dwFrameNumber = (DWORD)i;
        for (int s = 0; s < n; s++) {
            int slot, state;
            unsigned id, quality;
            if (fscanf(f, " S %d %d %u %u", &slot, &state, &id, &quality) != 4 || slot < 0 || slot >= 6) goto bad;
            NUI_SKELETON_DATA *d = &fr->SkeletonData[slot];
            d->eTrackingState = state;
            d->dwTrackingID = id;
            d->dwQualityFlags = quality;
            for (int j = 0; j < NUI_SKELETON_POSITION_COUNT; j++) {
                Vector4 *v = &d->SkeletonPositions[j];
                if (fscanf(f, "%f %f %f %d", &v->x, &v->y, &v->z, &d->eSkeletonPositionTrackingState[j]) != 4)
                    goto bad;
                v->w = 1.0f;
            }
        }
    }
    fclose(f);
    return 1;
bad:
    fclose(f);
    g_count = -1;
    return 0;
}

HRESULT NuiInitialize(DWORD dwFlags) {
    logf_("NuiInitialize");
    if (fail_is("NuiInitialize")) return E_NUI_DEVICE_NOT_CONNECTED;
    if (!(dwFlags & NUI_INITIALIZE_FLAG_USES_SKELETON)) return E_FAIL;
    g_initialized = load();
    return g_initialized ? S_OK : E_FAIL;
}

HRESULT NuiSkeletonTrackingEnable(HANDLE hNextFrameEvent, DWORD dwFlags) {
    logf_("NuiSkeletonTrackingEnable");
    if (!g_initialized || fail_is("NuiSkeletonTrackingEnable")) return E_FAIL;
    g_enabled = 1;
    return S_OK;
}

HRESULT NuiSkeletonGetNextFrame(DWORD dwMillisecondsToWait, NUI_SKELETON_FRAME *pSkeletonFrame) {
    if (!g_enabled || !pSkeletonFrame) return E_FAIL;
    if (g_next >= g_count) return E_NUI_FRAME_NO_DATA;
    *pSkeletonFrame = g_frames[g_next++];
    return S_OK;
}

void NuiShutdown(void) {
    logf_("NuiShutdown");
    g_initialized = g_enabled = 0;
    free(g_frames);
    g_frames = NULL;
    g_next = 0;
    g_count = -1;
}

long standin_sizeof(const char *what) {
    if (!strcmp(what, "NUI_SKELETON_DATA")) return (long)sizeof(NUI_SKELETON_DATA);
    if (!strcmp(what, "NUI_SKELETON_FRAME")) return (long)sizeof(NUI_SKELETON_FRAME);
    if (!strcmp(what, "SkeletonData")) return (long)offsetof(NUI_SKELETON_FRAME, SkeletonData);
    if (!strcmp(what, "eSkeletonPositionTrackingState"))
        return (long)offsetof(NUI_SKELETON_DATA, eSkeletonPositionTrackingState);
    return -1;
}
