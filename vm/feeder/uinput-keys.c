/* uinput-keys: a virtual keypad for the systemd VM test, as a wearer's
 * button board would appear (an input device the kernel names NAME, with
 * the keys a keypad has). Reads lines "CODE [HOLD_MS]" on stdin, presses
 * key CODE (linux/input-event-codes.h) for HOLD_MS (default 60) and prints
 * "pressed CODE SECONDS" with the CLOCK_REALTIME time of the press, so the
 * host can measure press-to-speech. The device goes away when stdin ends
 * (an unplug).
 *
 *   uinput-keys NAME
 */
#include <fcntl.h>
#include <linux/uinput.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <time.h>
#include <unistd.h>

static int emit(int fd, int type, int code, int value)
{
    struct input_event ie;
    memset(&ie, 0, sizeof ie);
    ie.type = type;
    ie.code = code;
    ie.value = value;
    return write(fd, &ie, sizeof ie) == (ssize_t)sizeof ie ? 0 : -1;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: uinput-keys NAME\n");
        return 2;
    }
    int fd = open("/dev/uinput", O_WRONLY | O_CLOEXEC);
    if (fd < 0) {
        perror("uinput-keys: /dev/uinput");
        return 1;
    }
    struct uinput_setup setup;
    memset(&setup, 0, sizeof setup);
    setup.id.bustype = BUS_USB;
    setup.id.vendor = 0x1209; /* pid.codes: for test devices */
    setup.id.product = 0x0001;
    strncpy(setup.name, argv[1], UINPUT_MAX_NAME_SIZE - 1);
    if (ioctl(fd, UI_SET_EVBIT, EV_KEY) < 0) {
        perror("uinput-keys: UI_SET_EVBIT");
        return 1;
    }
    for (int key = KEY_ESC; key <= KEY_KPDOT; key++)
        ioctl(fd, UI_SET_KEYBIT, key);
    int media[] = {KEY_MUTE, KEY_VOLUMEDOWN, KEY_VOLUMEUP, KEY_NEXTSONG, KEY_PLAYPAUSE, KEY_PREVIOUSSONG};
    for (unsigned i = 0; i < sizeof media / sizeof media[0]; i++)
        ioctl(fd, UI_SET_KEYBIT, media[i]);
    if (ioctl(fd, UI_DEV_SETUP, &setup) < 0 || ioctl(fd, UI_DEV_CREATE) < 0) {
        perror("uinput-keys: UI_DEV_CREATE");
        return 1;
    }
    printf("ready\n");
    fflush(stdout);
    char line[64];
    while (fgets(line, sizeof line, stdin)) {
        int code, hold = 60;
        if (sscanf(line, "%d %d", &code, &hold) < 1)
            continue;
        struct timespec t;
        clock_gettime(CLOCK_REALTIME, &t);
        if (emit(fd, EV_KEY, code, 1) || emit(fd, EV_SYN, SYN_REPORT, 0)) {
            perror("uinput-keys: write");
            return 1;
        }
        printf("pressed %d %ld.%09ld\n", code, (long)t.tv_sec, t.tv_nsec);
        fflush(stdout);
        usleep(hold * 1000);
        if (emit(fd, EV_KEY, code, 0) || emit(fd, EV_SYN, SYN_REPORT, 0)) {
            perror("uinput-keys: write");
            return 1;
        }
    }
    ioctl(fd, UI_DEV_DESTROY);
    close(fd);
    return 0;
}
