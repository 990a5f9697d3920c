# Shared by the VM tests (sourced, not run): the cache, Debian's kernel, a
# guest root file system from Debian's packages, a busybox initramfs with the
# kernel modules a test needs, and one qemu boot (TCG) with a 9p share.
#
# Nothing here touches the host's own kernel, modules or packages: kernels
# and packages are unpacked into $VM_CACHE, guests run in qemu-system.

VM_CACHE=${ROOMSENSE_VM_CACHE:-$HOME/.cache/roomsense-vm}
VM_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# The Debian mirror of the host's apt sources (the one registry reachable).
VM_MIRRORS=("deb http://deb.debian.org/debian bookworm main"
    "deb http://deb.debian.org/debian-security bookworm-security main")

vm_die() {
    echo "vm: $*" >&2
    exit 1
}

# Time stamps for the step's summary: vm_time LABEL START_SECONDS.
vm_time() {
    printf 'vm: %-34s %4ds\n' "$1" $((SECONDS - $2))
}

# A guest root file system from Debian packages, extracted (no maintainer
# scripts run, so arm64 needs no emulation): the packages named and their
# dependencies. Cached by architecture and package list; prints its folder.
#   vm_rootfs ARCH NAME PKG,PKG,...
vm_rootfs() {
    local arch=$1 name=$2 packages=$3
    local key
    key=$(printf '%s %s\n' "$arch" "$packages" | sha256sum | cut -c1-12)
    local dir=$VM_CACHE/rootfs/$name-$arch-$key
    if [[ ! -f $dir.complete ]]; then
        rm -rf "$dir"
        mkdir -p "$dir"
        echo "vm: building the $arch guest root file system ($packages)" >&2
        mmdebstrap --quiet --variant=extract --arch="$arch" --include="$packages" \
            bookworm "$dir" "${VM_MIRRORS[@]}" >&2 ||
            vm_die "mmdebstrap failed to extract the $arch root file system into $dir"
        touch "$dir.complete"
    fi
    echo "$dir"
}

# A bootable guest root file system with systemd as PID 1, from Debian
# packages installed by mmdebstrap (maintainer scripts run: the host's
# architecture only), packed as a newc cpio the kernel unpacks as its root
# (nothing to mount, no block device to emulate). Documentation, man pages
# and translations are left out while building; dpkg in the guest installs
# everything again. The essential set's init-system-helpers pulls in
# usrmerge, and with it all of perl (50 MB to unpack at each boot), for a
# root that mmdebstrap made merged already: purged again. Cached by
# architecture, package list and recipe (bump VM_SYSTEM_RECIPE when the
# hooks change); prints the cpio's path.  vm_system_rootfs ARCH NAME PKG,PKG,...
VM_SYSTEM_RECIPE=2
vm_system_rootfs() {
    local arch=$1 name=$2 packages=$3
    local key
    key=$(printf 'system %s %s %s\n' "$VM_SYSTEM_RECIPE" "$arch" "$packages" | sha256sum | cut -c1-12)
    local cpio=$VM_CACHE/rootfs/$name-$arch-$key.cpio
    if [[ ! -f $cpio ]]; then
        [[ $arch == "$(dpkg --print-architecture)" ]] ||
            vm_die "a systemd root file system for $arch needs its maintainer scripts run: only $(dpkg --print-architecture) here"
        local dir=$VM_CACHE/rootfs/$name-$arch-$key.tmp
        rm -rf "$dir"
        mkdir -p "$dir"
        echo "vm: building the $arch systemd root file system ($packages)" >&2
        mmdebstrap --quiet --mode=root --variant=essential --arch="$arch" --include="$packages" \
            --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-exclude=/usr/share/man/*' \
            --dpkgopt='path-exclude=/usr/share/locale/*' --dpkgopt='path-exclude=/usr/share/info/*' \
            --customize-hook='rm -f "$1"/etc/dpkg/dpkg.cfg.d/99mmdebstrap' \
            --customize-hook='chroot "$1" dpkg --purge usrmerge libfile-find-rule-perl libnumber-compare-perl libtext-glob-perl perl libperl5.36 perl-modules-5.36 >/dev/null' \
            bookworm "$dir" "${VM_MIRRORS[@]}" >&2 ||
            vm_die "mmdebstrap failed to build the $arch root file system in $dir"
        vm_initramfs "$dir" "$cpio.tmp"
        mv "$cpio.tmp" "$cpio"
        rm -rf "$dir"
    fi
    echo "$cpio"
}

# Copies the modules named (and everything modprobe says they depend on)
# from the kernel at KDIR into ROOT/lib/modules, then runs depmod there, so
# `modprobe` inside the guest resolves them.  vm_modules KDIR ROOT MOD...
vm_modules() {
    local kdir=$1 root=$2
    shift 2
    local kver
    kver=$(basename "$(echo "$kdir"/lib/modules/*)")
    # The package ships no modules.dep (its postinst makes it): make it once.
    [[ -f $kdir/lib/modules/$kver/modules.dep ]] || depmod -b "$kdir" "$kver"
    local mod line path
    for mod in "$@"; do
        while read -r line; do
            case $line in
            insmod\ *)
                path=${line#insmod }
                path=${path%% *}
                install -D -m 0644 "$path" "$root/lib/modules/$kver/${path#"$kdir"/lib/modules/"$kver"/}"
                ;;
            builtin\ *) ;;
            *) vm_die "modprobe said '$line' for $mod in $kdir" ;;
            esac
        done < <(modprobe -d "$kdir" -S "$kver" --show-depends "$mod" ||
            vm_die "kernel $kver in $kdir has no module $mod")
    done
    cp "$kdir/lib/modules/$kver/modules.order" "$kdir/lib/modules/$kver/modules.builtin" \
        "$kdir/lib/modules/$kver/modules.builtin.modinfo" \
        "$root/lib/modules/$kver/"
    depmod -b "$root" "$kver"
}

# Packs ROOT into a newc cpio the kernel unpacks as its first root; not
# compressed: the emulated CPU would spend seconds inflating the frames.
#   vm_initramfs ROOT OUT
vm_initramfs() {
    (cd "$1" && find . -print0 | cpio --null --create --format=newc --quiet) >"$2"
}

# Boots KERNEL with INITRD under TCG with 2 vCPUs, SHARE as 9p tag `share`,
# serial console to LOG; gives up after TIMEOUT seconds. $VM_APPEND is added
# to the kernel's command line.
#   vm_boot ARCH KERNEL INITRD SHARE LOG TIMEOUT [EXTRA_QEMU_ARGS...]
vm_boot() {
    local arch=$1 kernel=$2 initrd=$3 share=$4 log=$5 timeout=$6
    shift 6
    local qemu console kargs=
    local -a machine
    case $arch in
    amd64)
        # no_timer_check: on a loaded host the emulated CPU falls behind
        # the emulated PIT while the kernel checks that the IO-APIC timer
        # ticks, and it panics ("IO-APIC + timer doesn't work!", seen in CI
        # beside two other builds); the check is for broken boards.
        qemu=qemu-system-x86_64 console=ttyS0 kargs=" no_timer_check"
        machine=(-M q35 -cpu max)
        ;;
    arm64)
        qemu=qemu-system-aarch64 console=ttyAMA0
        # The board's core; `virt` has PCIe, so the same virtio-pci devices.
        machine=(-M virt -cpu cortex-a72)
        ;;
    esac
    # TCG, never KVM: the brief's machines cannot boot a stock kernel with it.
    timeout --foreground "$timeout" "$qemu" "${machine[@]}" -accel tcg,thread=multi -smp 2 -m 2048 \
        -display none -no-reboot -serial "file:$log" -monitor none \
        -kernel "$kernel" -initrd "$initrd" \
        -append "console=$console panic=-1 quiet loglevel=4$kargs${VM_APPEND:+ $VM_APPEND}" \
        -virtfs "local,path=$share,mount_tag=share,security_model=none,id=share" \
        "$@" </dev/null
}

# busybox's applets as links in ROOT where Debian's packages put nothing
# (the guest's shell, mount, sleep ...). The host's busybox-static lists
# them: the same package version as the guest's, whatever its architecture.
vm_busybox_links() {
    local root=$1 applet
    for applet in $(busybox --list-full); do
        if [[ ! -e $root/$applet && ! -L $root/$applet ]]; then
            mkdir -p "$root/$(dirname "$applet")"
            ln -s /bin/busybox "$root/$applet"
        fi
    done
}
