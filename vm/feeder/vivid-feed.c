/*
 * vivid-feed: streams still frames into a V4L2 video output node (vivid's
 * HDMI output, looped into its capture node) through mmap buffers.
 *
 *   vivid-feed DEVICE FRAMES_DIR FIRST LAST
 *
 * Shows FRAMES_DIR/NNNNN.yuyv (raw frames of the node's current format,
 * set beforehand with v4l2-ctl) starting at FIRST; each SIGUSR1 moves on
 * to the next frame, up to LAST, which is then held. Prints the index of
 * each frame once it is queued. Exits 0 when the device goes away (vivid's
 * disconnect control, rmmod) or on SIGTERM.
 *
 * Why not v4l2-ctl --stream-from: it copies every buffer from its input,
 * 24 frames of 1.8 MB a second through a pipe, which under TCG takes the
 * CPU the daemon under test needs. Here a buffer is copied only when the
 * frame changes; at rest the feed costs one DQBUF/QBUF per output frame.
 * All buffers stay queued, so vivid's loop always has an output frame.
 */
#include <errno.h>
#include <fcntl.h>
#include <linux/videodev2.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#define BUFFERS 4

static volatile sig_atomic_t advance;
static volatile sig_atomic_t stop;

static void on_usr1(int sig) { (void)sig; advance++; }
static void on_term(int sig) { (void)sig; stop = 1; }

static int xioctl(int fd, unsigned long req, void *arg)
{
    int r;
    do
        r = ioctl(fd, req, arg);
    while (r < 0 && errno == EINTR && !stop);
    return r;
}

/* Reads frame `index` of `dir` into `frame` (exactly `size` bytes). */
static int load(const char *dir, long index, unsigned char *frame, size_t size)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%05ld.yuyv", dir, index);
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "vivid-feed: cannot open %s: %s\n", path, strerror(errno));
        return -1;
    }
    size_t got = fread(frame, 1, size, f);
    fclose(f);
    if (got != size) {
        fprintf(stderr, "vivid-feed: %s has %zu bytes, the format needs %zu\n", path, got, size);
        return -1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: vivid-feed DEVICE FRAMES_DIR FIRST LAST\n");
        return 2;
    }
    const char *dev = argv[1], *dir = argv[2];
    long index = atol(argv[3]), last = atol(argv[4]);

    struct sigaction sa = {0};
    sa.sa_handler = on_usr1;
    sigaction(SIGUSR1, &sa, NULL);
    sa.sa_handler = on_term;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);

    int fd = open(dev, O_RDWR);
    if (fd < 0) {
        fprintf(stderr, "vivid-feed: cannot open %s: %s\n", dev, strerror(errno));
        return 1;
    }
    struct v4l2_format fmt = {.type = V4L2_BUF_TYPE_VIDEO_OUTPUT};
    if (xioctl(fd, VIDIOC_G_FMT, &fmt) < 0) {
        fprintf(stderr, "vivid-feed: VIDIOC_G_FMT on %s: %s\n", dev, strerror(errno));
        return 1;
    }
    size_t size = fmt.fmt.pix.sizeimage;
    unsigned char *frame = malloc(size);
    if (!frame || load(dir, index, frame, size) < 0)
        return 1;

    struct v4l2_requestbuffers req = {.count = BUFFERS, .type = V4L2_BUF_TYPE_VIDEO_OUTPUT, .memory = V4L2_MEMORY_MMAP};
    if (xioctl(fd, VIDIOC_REQBUFS, &req) < 0 || req.count < 2) {
        fprintf(stderr, "vivid-feed: VIDIOC_REQBUFS on %s: %s\n", dev, strerror(errno));
        return 1;
    }
    unsigned char *mem[BUFFERS];
    long shown[BUFFERS];
    for (unsigned i = 0; i < req.count; i++) {
        struct v4l2_buffer b = {.index = i, .type = V4L2_BUF_TYPE_VIDEO_OUTPUT, .memory = V4L2_MEMORY_MMAP};
        if (xioctl(fd, VIDIOC_QUERYBUF, &b) < 0) {
            fprintf(stderr, "vivid-feed: VIDIOC_QUERYBUF: %s\n", strerror(errno));
            return 1;
        }
        mem[i] = mmap(NULL, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd, b.m.offset);
        if (mem[i] == MAP_FAILED) {
            fprintf(stderr, "vivid-feed: mmap: %s\n", strerror(errno));
            return 1;
        }
        memcpy(mem[i], frame, size);
        shown[i] = index;
        b.bytesused = size;
        b.field = V4L2_FIELD_NONE;
        if (xioctl(fd, VIDIOC_QBUF, &b) < 0) {
            fprintf(stderr, "vivid-feed: VIDIOC_QBUF: %s\n", strerror(errno));
            return 1;
        }
    }
    int type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    if (xioctl(fd, VIDIOC_STREAMON, &type) < 0) {
        fprintf(stderr, "vivid-feed: VIDIOC_STREAMON: %s\n", strerror(errno));
        return 1;
    }
    printf("%ld\n", index);
    fflush(stdout);

    while (!stop) {
        if (advance && index < last) {
            advance--;
            if (load(dir, index + 1, frame, size) < 0)
                return 1;
            index++;
            printf("%ld\n", index);
            fflush(stdout);
        }
        struct v4l2_buffer b = {.type = V4L2_BUF_TYPE_VIDEO_OUTPUT, .memory = V4L2_MEMORY_MMAP};
        if (xioctl(fd, VIDIOC_DQBUF, &b) < 0) {
            if (stop)
                break;
            fprintf(stderr, "vivid-feed: %s went away (VIDIOC_DQBUF: %s)\n", dev, strerror(errno));
            return 0;
        }
        if (shown[b.index] != index) {
            memcpy(mem[b.index], frame, size);
            shown[b.index] = index;
        }
        b.bytesused = size;
        b.field = V4L2_FIELD_NONE;
        if (xioctl(fd, VIDIOC_QBUF, &b) < 0) {
            if (stop)
                break;
            fprintf(stderr, "vivid-feed: %s went away (VIDIOC_QBUF: %s)\n", dev, strerror(errno));
            return 0;
        }
    }
    return 0;
}
