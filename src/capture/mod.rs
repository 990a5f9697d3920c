//! Everything that yields [`Frame`](crate::frame::Frame)s: the live V4L2
//! camera, recorded-video and image replay, and still-image decoding.

pub mod still;
