//! The binding: `repr(C)` mirrors of `/usr/include/vl/dsift.h` (0.9.21) and
//! the four exported functions. The header's getters and
//! `vl_dsift_set_flat_window` are `static inline`, absent from `libvl.so`,
//! so they are re-done here as field accesses, exactly as the header does.
//!
//! Shared by `tests/vlfeat_dsift.rs` (the comparison) and `benches/dsift.rs`.

use std::ffi::c_int;
use std::ptr::NonNull;

use libloading::Library;

/// `VlDsiftKeypoint`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Keypoint {
    pub x: f64,
    pub y: f64,
    /// Never written by `vl_dsift_process` (uninitialised memory).
    pub s: f64,
    /// The descriptor's mass before normalisation.
    pub norm: f64,
}

/// `VlDsiftDescriptorGeometry`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct Geometry {
    num_bin_t: c_int,
    num_bin_x: c_int,
    num_bin_y: c_int,
    bin_size_x: c_int,
    bin_size_y: c_int,
}

/// `VlDsiftFilter`; only read and `use_flat_window` written from Rust.
#[repr(C)]
struct Filter {
    im_width: c_int,
    im_height: c_int,
    step_x: c_int,
    step_y: c_int,
    bound_min_x: c_int,
    bound_min_y: c_int,
    bound_max_x: c_int,
    bound_max_y: c_int,
    geom: Geometry,
    use_flat_window: c_int,
    window_size: f64,
    num_frames: c_int,
    descr_size: c_int,
    frames: *const Keypoint,
    descrs: *const f32,
    num_bin_alloc: c_int,
    num_frame_alloc: c_int,
    num_grad_alloc: c_int,
    grads: *mut *mut f32,
    conv_tmp1: *mut f32,
    conv_tmp2: *mut f32,
}

// Offsets as gcc lays the header out on x86-64.
const _: () = assert!(std::mem::size_of::<Keypoint>() == 32);
const _: () = assert!(std::mem::size_of::<Filter>() == 128);
const _: () = assert!(std::mem::offset_of!(Filter, use_flat_window) == 52);
const _: () = assert!(std::mem::offset_of!(Filter, window_size) == 56);
const _: () = assert!(std::mem::offset_of!(Filter, num_frames) == 64);
const _: () = assert!(std::mem::offset_of!(Filter, frames) == 72);
const _: () = assert!(std::mem::offset_of!(Filter, descrs) == 80);
const _: () = assert!(std::mem::offset_of!(Filter, grads) == 104);

type NewBasic = unsafe extern "C" fn(c_int, c_int, c_int, c_int) -> *mut Filter;
type Process = unsafe extern "C" fn(*mut Filter, *const f32);
type Delete = unsafe extern "C" fn(*mut Filter);

/// Names tried in order: the dev symlink, then the runtime sonames.
pub const LIBRARY_NAMES: [&str; 3] = ["libvl.so", "libvl.so.1", "libvl.so.0"];

/// The loaded library and its dense SIFT entry points.
#[derive(Debug)]
pub struct Vlfeat {
    new_basic: NewBasic,
    process: Process,
    delete: Delete,
    /// Which of [`LIBRARY_NAMES`] loaded.
    pub name: &'static str,
    _lib: Library,
}

impl Vlfeat {
    /// Open libvl; the error says what was tried and how to install it.
    pub fn load() -> Result<Self, String> {
        let mut errors = Vec::new();
        for name in LIBRARY_NAMES {
            // SAFETY: libvl's initialiser only sets up its global state.
            match unsafe { Library::new(name) } {
                Ok(lib) => return Self::bind(lib, name),
                Err(e) => errors.push(format!("{name}: {e}")),
            }
        }
        Err(format!(
            "cannot load VLFeat ({}); install it with `apt-get install libvlfeat-dev`",
            errors.join("; ")
        ))
    }

    fn bind(lib: Library, name: &'static str) -> Result<Self, String> {
        // SAFETY: the types are the prototypes of /usr/include/vl/dsift.h.
        unsafe {
            let sym = |s: &str| format!("{name} has no {s}; is it VLFeat 0.9.x?");
            let new_basic = *lib
                .get::<NewBasic>(b"vl_dsift_new_basic\0")
                .map_err(|_| sym("vl_dsift_new_basic"))?;
            let process = *lib
                .get::<Process>(b"vl_dsift_process\0")
                .map_err(|_| sym("vl_dsift_process"))?;
            let delete = *lib
                .get::<Delete>(b"vl_dsift_delete\0")
                .map_err(|_| sym("vl_dsift_delete"))?;
            Ok(Vlfeat {
                new_basic,
                process,
                delete,
                name,
                _lib: lib,
            })
        }
    }

    /// `vl_dsift_new_basic(width, height, step, bin)` then
    /// `vl_dsift_set_flat_window(f, true)`.
    pub fn dsift(&self, width: u32, height: u32, step: u32, bin: u32) -> DsiftFilter<'_> {
        let (w, h) = (width as c_int, height as c_int);
        // SAFETY: plain constructor; the pointer is checked below.
        let raw = unsafe { (self.new_basic)(w, h, step as c_int, bin as c_int) };
        let Some(raw) = NonNull::new(raw) else {
            panic!("vl_dsift_new_basic({w}, {h}, {step}, {bin}) returned NULL")
        };
        // SAFETY: `raw` is a live filter; this is the header's
        // `vl_dsift_set_flat_window` body.
        let f = unsafe {
            (*raw.as_ptr()).use_flat_window = 1;
            &*raw.as_ptr()
        };
        // The layout mirror is right if the fields read back as set.
        assert_eq!((f.im_width, f.im_height), (w, h), "VlDsiftFilter layout");
        assert_eq!((f.step_x, f.step_y), (step as c_int, step as c_int));
        assert_eq!((f.bound_min_x, f.bound_min_y), (0, 0));
        assert_eq!((f.bound_max_x, f.bound_max_y), (w - 1, h - 1));
        let g = f.geom;
        assert_eq!((g.num_bin_t, g.num_bin_x, g.num_bin_y), (8, 4, 4));
        assert_eq!((g.bin_size_x, g.bin_size_y), (bin as c_int, bin as c_int));
        assert_eq!(f.window_size, 2.0);
        assert_eq!(f.descr_size, 128);
        DsiftFilter {
            lib: self,
            raw,
            len: (width as usize) * (height as usize),
        }
    }
}

/// One `VlDsiftFilter`, deleted on drop.
#[derive(Debug)]
pub struct DsiftFilter<'a> {
    lib: &'a Vlfeat,
    raw: NonNull<Filter>,
    len: usize,
}

impl DsiftFilter<'_> {
    /// `vl_dsift_process` on a row-major image of the filter's size.
    pub fn process(&mut self, image: &[f32]) {
        assert_eq!(
            image.len(),
            self.len,
            "image size differs from the filter's"
        );
        // SAFETY: the image has width * height floats, as VLFeat reads.
        unsafe { (self.lib.process)(self.raw.as_ptr(), image.as_ptr()) }
    }

    fn filter(&self) -> &Filter {
        // SAFETY: live until drop.
        unsafe { self.raw.as_ref() }
    }

    /// `vl_dsift_get_keypoints` / `vl_dsift_get_keypoint_num`.
    pub fn keypoints(&self) -> &[Keypoint] {
        let f = self.filter();
        let n = f.num_frames as usize;
        if n == 0 || f.frames.is_null() {
            return &[];
        }
        // SAFETY: VLFeat allocated num_frames keypoints after process.
        unsafe { std::slice::from_raw_parts(f.frames, n) }
    }

    /// `vl_dsift_get_descriptors`: keypoint count x descriptor size.
    pub fn descriptors(&self) -> &[f32] {
        let f = self.filter();
        let n = f.num_frames as usize * f.descr_size as usize;
        if n == 0 || f.descrs.is_null() {
            return &[];
        }
        // SAFETY: VLFeat allocated this many floats after process.
        unsafe { std::slice::from_raw_parts(f.descrs, n) }
    }
}

impl Drop for DsiftFilter<'_> {
    fn drop(&mut self) {
        // SAFETY: created by vl_dsift_new_basic, deleted once.
        unsafe { (self.lib.delete)(self.raw.as_ptr()) }
    }
}
