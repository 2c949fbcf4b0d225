//! A thin, safe layer over Embree 3 (Debian's `libembree-dev` 3.13.5), written by hand.
//!
//! Only what the renderer needs is bound: a device, a scene of triangle meshes and user
//! geometries, and single-ray `rtcIntersect1` / `rtcOccluded1` queries.
//!
//! * [`Device`] wraps `RTCDevice`; Embree errors (reported through the device error callback and
//!   `rtcGetDeviceError`) become [`crate::error::Error`]s.
//! * [`SceneBuilder`] collects geometries; [`SceneBuilder::commit`] builds the BVH and returns a
//!   [`Scene`], which only answers queries. Embree scenes are thread-safe for queries after commit,
//!   so [`Scene`] is `Send + Sync`; the typestate makes querying an uncommitted scene impossible.
//! * Triangle vertex buffers are allocated with 16 bytes of padding past the last vertex, as
//!   Embree reads each vertex with a 16-byte SSE load.
//! * `rtcInitIntersectContext` is an inline function in the C header; it is reimplemented here
//!   ([`RTCIntersectContext::new`]) for this build (`RTC_MAX_INSTANCE_LEVEL_COUNT` = 1,
//!   `RTC_MIN_WIDTH` = 0).
//!
//! Struct layouts follow `rtcore_ray.h`, `rtcore_common.h` and `rtcore_geometry.h`; the sizes and
//! alignments are checked at compile time against the values `gcc` reports for these headers.

#![allow(non_camel_case_types, non_snake_case)]

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::ptr::NonNull;
use std::sync::Mutex;

use crate::error::{Error, Result};
use crate::math::{Aabb, Vec3};

// ---------------------------------------------------------------------------------------------
// Raw FFI
// ---------------------------------------------------------------------------------------------

/// Opaque `RTCDeviceTy`.
#[repr(C)]
#[allow(dead_code)]
struct RTCDeviceTy {
    _private: [u8; 0],
}
/// Opaque `RTCSceneTy`.
#[repr(C)]
#[allow(dead_code)]
struct RTCSceneTy {
    _private: [u8; 0],
}
/// Opaque `RTCGeometryTy`.
#[repr(C)]
#[allow(dead_code)]
struct RTCGeometryTy {
    _private: [u8; 0],
}
/// Opaque `RTCBufferTy`.
#[repr(C)]
#[allow(dead_code)]
struct RTCBufferTy {
    _private: [u8; 0],
}

type RTCDevice = *mut RTCDeviceTy;
type RTCScene = *mut RTCSceneTy;
type RTCGeometry = *mut RTCGeometryTy;
type RTCBuffer = *mut RTCBufferTy;

/// `RTC_INVALID_GEOMETRY_ID`.
const RTC_INVALID_GEOMETRY_ID: u32 = u32::MAX;

const RTC_ERROR_NONE: c_int = 0;
const RTC_SCENE_FLAG_ROBUST: c_int = 1 << 2;
const RTC_SCENE_FLAG_NONE: c_int = 0;
const RTC_BUILD_QUALITY_HIGH: c_int = 2;
const RTC_GEOMETRY_TYPE_TRIANGLE: c_int = 0;
const RTC_GEOMETRY_TYPE_USER: c_int = 120;
const RTC_BUFFER_TYPE_INDEX: c_int = 0;
const RTC_BUFFER_TYPE_VERTEX: c_int = 1;
const RTC_FORMAT_UINT3: c_int = 0x5003;
const RTC_FORMAT_FLOAT3: c_int = 0x9003;
const RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT: c_int = 0;

/// `struct RTCRay` (48 bytes, 16-byte aligned).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug)]
#[allow(dead_code)]
struct RTCRay {
    pub org_x: f32,
    pub org_y: f32,
    pub org_z: f32,
    pub tnear: f32,
    pub dir_x: f32,
    pub dir_y: f32,
    pub dir_z: f32,
    pub time: f32,
    pub tfar: f32,
    pub mask: c_uint,
    pub id: c_uint,
    pub flags: c_uint,
}

impl RTCRay {
    /// A ray `o + t·d`, t in (tnear, tfar), that hits everything (full mask).
    #[inline]
    fn new(o: Vec3, d: Vec3, tnear: f32, tfar: f32) -> RTCRay {
        RTCRay {
            org_x: o.x,
            org_y: o.y,
            org_z: o.z,
            tnear,
            dir_x: d.x,
            dir_y: d.y,
            dir_z: d.z,
            time: 0.0,
            tfar,
            mask: u32::MAX,
            id: 0,
            flags: 0,
        }
    }
}

/// `struct RTCHit` (32 bytes, 16-byte aligned).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug)]
#[allow(dead_code)]
struct RTCHit {
    pub Ng_x: f32,
    pub Ng_y: f32,
    pub Ng_z: f32,
    pub u: f32,
    pub v: f32,
    pub primID: c_uint,
    pub geomID: c_uint,
    pub instID: [c_uint; 1],
}

/// `struct RTCRayHit` (80 bytes, 16-byte aligned).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug)]
#[allow(dead_code)]
struct RTCRayHit {
    pub ray: RTCRay,
    pub hit: RTCHit,
}

/// `struct RTCBounds`.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug)]
#[allow(dead_code)]
struct RTCBounds {
    pub lower_x: f32,
    pub lower_y: f32,
    pub lower_z: f32,
    pub align0: f32,
    pub upper_x: f32,
    pub upper_y: f32,
    pub upper_z: f32,
    pub align1: f32,
}

type RTCFilterFunctionN = Option<unsafe extern "C" fn(args: *const c_void)>;

/// `struct RTCIntersectContext` for `RTC_MAX_INSTANCE_LEVEL_COUNT` = 1 and `RTC_MIN_WIDTH` = 0.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
#[allow(dead_code)]
struct RTCIntersectContext {
    pub flags: c_int,
    pub filter: RTCFilterFunctionN,
    pub instID: [c_uint; 1],
}

impl RTCIntersectContext {
    /// The header's inline `rtcInitIntersectContext`.
    #[inline(always)]
    fn new() -> Self {
        RTCIntersectContext {
            flags: RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT,
            filter: None,
            instID: [RTC_INVALID_GEOMETRY_ID],
        }
    }
}

impl Default for RTCIntersectContext {
    fn default() -> Self {
        Self::new()
    }
}

/// `struct RTCBoundsFunctionArguments`.
#[repr(C)]
#[allow(dead_code)]
struct RTCBoundsFunctionArguments {
    pub geometryUserPtr: *mut c_void,
    pub primID: c_uint,
    pub timeStep: c_uint,
    pub bounds_o: *mut RTCBounds,
}

/// `struct RTCIntersectFunctionNArguments`.
#[repr(C)]
#[allow(dead_code)]
struct RTCIntersectFunctionNArguments {
    pub valid: *mut c_int,
    pub geometryUserPtr: *mut c_void,
    pub primID: c_uint,
    pub context: *mut RTCIntersectContext,
    /// SOA ray-hit packet of width `N` (`RTCRayHitN`).
    pub rayhit: *mut c_void,
    pub N: c_uint,
    pub geomID: c_uint,
}

/// `struct RTCOccludedFunctionNArguments`.
#[repr(C)]
#[allow(dead_code)]
struct RTCOccludedFunctionNArguments {
    pub valid: *mut c_int,
    pub geometryUserPtr: *mut c_void,
    pub primID: c_uint,
    pub context: *mut RTCIntersectContext,
    /// SOA ray packet of width `N` (`RTCRayN`).
    pub ray: *mut c_void,
    pub N: c_uint,
    pub geomID: c_uint,
}

type RTCErrorFunction = Option<unsafe extern "C" fn(user: *mut c_void, code: c_int, msg: *const c_char)>;
type RTCBoundsFunction = Option<unsafe extern "C" fn(args: *const RTCBoundsFunctionArguments)>;
type RTCIntersectFunctionN = Option<unsafe extern "C" fn(args: *const RTCIntersectFunctionNArguments)>;
type RTCOccludedFunctionN = Option<unsafe extern "C" fn(args: *const RTCOccludedFunctionNArguments)>;

// Layouts as gcc reports them for Embree 3.13.5's headers.
const _: () = {
    assert!(std::mem::size_of::<RTCRay>() == 48 && std::mem::align_of::<RTCRay>() == 16);
    assert!(std::mem::size_of::<RTCHit>() == 32 && std::mem::align_of::<RTCHit>() == 16);
    assert!(std::mem::size_of::<RTCRayHit>() == 80 && std::mem::align_of::<RTCRayHit>() == 16);
    assert!(std::mem::offset_of!(RTCRayHit, hit) == 48);
    assert!(std::mem::size_of::<RTCIntersectContext>() == 24);
    assert!(std::mem::offset_of!(RTCIntersectContext, filter) == 8);
    assert!(std::mem::offset_of!(RTCIntersectContext, instID) == 16);
    assert!(std::mem::size_of::<RTCBounds>() == 32);
    assert!(std::mem::size_of::<RTCBoundsFunctionArguments>() == 24);
    assert!(std::mem::offset_of!(RTCBoundsFunctionArguments, bounds_o) == 16);
    assert!(std::mem::size_of::<RTCIntersectFunctionNArguments>() == 48);
    assert!(std::mem::offset_of!(RTCIntersectFunctionNArguments, primID) == 16);
    assert!(std::mem::offset_of!(RTCIntersectFunctionNArguments, context) == 24);
    assert!(std::mem::offset_of!(RTCIntersectFunctionNArguments, rayhit) == 32);
    assert!(std::mem::offset_of!(RTCIntersectFunctionNArguments, N) == 40);
    assert!(std::mem::offset_of!(RTCIntersectFunctionNArguments, geomID) == 44);
    assert!(std::mem::size_of::<RTCOccludedFunctionNArguments>() == 48);
    assert!(std::mem::offset_of!(RTCOccludedFunctionNArguments, ray) == 32);
    assert!(std::mem::offset_of!(RTCOccludedFunctionNArguments, geomID) == 44);
};

#[link(name = "embree3")]
extern "C" {
    fn rtcNewDevice(config: *const c_char) -> RTCDevice;
    fn rtcReleaseDevice(device: RTCDevice);
    fn rtcGetDeviceError(device: RTCDevice) -> c_int;
    fn rtcSetDeviceErrorFunction(device: RTCDevice, error: RTCErrorFunction, user: *mut c_void);

    fn rtcNewScene(device: RTCDevice) -> RTCScene;
    fn rtcReleaseScene(scene: RTCScene);
    fn rtcSetSceneFlags(scene: RTCScene, flags: c_int);
    fn rtcSetSceneBuildQuality(scene: RTCScene, quality: c_int);
    fn rtcAttachGeometryByID(scene: RTCScene, geometry: RTCGeometry, id: c_uint);
    fn rtcCommitScene(scene: RTCScene);
    fn rtcIntersect1(scene: RTCScene, context: *mut RTCIntersectContext, rayhit: *mut RTCRayHit);
    fn rtcOccluded1(scene: RTCScene, context: *mut RTCIntersectContext, ray: *mut RTCRay);

    fn rtcNewGeometry(device: RTCDevice, kind: c_int) -> RTCGeometry;
    fn rtcReleaseGeometry(geometry: RTCGeometry);
    fn rtcCommitGeometry(geometry: RTCGeometry);
    fn rtcSetGeometryBuildQuality(geometry: RTCGeometry, quality: c_int);
    fn rtcSetGeometryBuffer(
        geometry: RTCGeometry,
        kind: c_int,
        slot: c_uint,
        format: c_int,
        buffer: RTCBuffer,
        byte_offset: usize,
        byte_stride: usize,
        item_count: usize,
    );
    fn rtcSetGeometryUserPrimitiveCount(geometry: RTCGeometry, count: c_uint);
    fn rtcSetGeometryUserData(geometry: RTCGeometry, ptr: *mut c_void);
    fn rtcSetGeometryBoundsFunction(geometry: RTCGeometry, bounds: RTCBoundsFunction, user: *mut c_void);
    fn rtcSetGeometryIntersectFunction(geometry: RTCGeometry, intersect: RTCIntersectFunctionN);
    fn rtcSetGeometryOccludedFunction(geometry: RTCGeometry, occluded: RTCOccludedFunctionN);

    fn rtcNewBuffer(device: RTCDevice, byte_size: usize) -> RTCBuffer;
    fn rtcGetBufferData(buffer: RTCBuffer) -> *mut c_void;
    fn rtcReleaseBuffer(buffer: RTCBuffer);
}

// ---------------------------------------------------------------------------------------------
// Device
// ---------------------------------------------------------------------------------------------

fn error_name(code: c_int) -> &'static str {
    match code {
        1 => "unknown error",
        2 => "invalid argument",
        3 => "invalid operation",
        4 => "out of memory",
        5 => "unsupported CPU",
        6 => "cancelled",
        _ => "error",
    }
}

/// Collects the messages of Embree's error callback.
#[derive(Default)]
struct ErrorSink {
    last: Mutex<Option<String>>,
}

unsafe extern "C" fn error_callback(user: *mut c_void, code: c_int, msg: *const c_char) {
    if user.is_null() {
        return;
    }
    // SAFETY: `user` is the `ErrorSink` boxed by the device, alive as long as the device.
    let sink = unsafe { &*(user as *const ErrorSink) };
    let text = if msg.is_null() {
        String::new()
    } else {
        // SAFETY: Embree passes a NUL-terminated string.
        unsafe { CStr::from_ptr(msg) }.to_string_lossy().into_owned()
    };
    if let Ok(mut last) = sink.last.lock() {
        *last = Some(format!("{} ({})", text, error_name(code)));
    }
}

/// An Embree device.
pub struct Device {
    raw: NonNull<RTCDeviceTy>,
    // Dropped after the device is released (fields drop after `Drop::drop`).
    sink: Box<ErrorSink>,
}

// SAFETY: Embree devices may be used from any thread; the error sink is behind a mutex.
unsafe impl Send for Device {}
// SAFETY: as above.
unsafe impl Sync for Device {}

impl Device {
    /// Create a device with an Embree configuration string (e.g. `"threads=4"`, or `""`).
    pub fn new(config: &str) -> Result<Device> {
        let cfg = CString::new(config).map_err(|_| Error::msg("Embree: configuration string contains a NUL byte"))?;
        // SAFETY: `cfg` is a valid C string.
        let raw = unsafe { rtcNewDevice(cfg.as_ptr()) };
        let Some(raw) = NonNull::new(raw) else {
            // SAFETY: a null device asks for the error of device creation.
            let code = unsafe { rtcGetDeviceError(std::ptr::null_mut()) };
            return Err(Error::msg(format!("Embree: cannot create a device: {}", error_name(code))));
        };
        let sink = Box::<ErrorSink>::default();
        // SAFETY: the sink outlives the device (see field order / Drop).
        unsafe {
            rtcSetDeviceErrorFunction(raw.as_ptr(), Some(error_callback), &*sink as *const ErrorSink as *mut c_void)
        };
        Ok(Device { raw, sink })
    }

    /// Turn a pending Embree error into an `Error` that mentions `what`.
    fn check(&self, what: &str) -> Result<()> {
        // SAFETY: valid device.
        let code = unsafe { rtcGetDeviceError(self.raw.as_ptr()) };
        let msg = self.sink.last.lock().ok().and_then(|mut m| m.take());
        if code == RTC_ERROR_NONE && msg.is_none() {
            return Ok(());
        }
        let detail = msg.unwrap_or_else(|| error_name(code).to_string());
        Err(Error::msg(format!("Embree: {}: {}", what, detail)))
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: we own one reference.
        unsafe { rtcReleaseDevice(self.raw.as_ptr()) };
    }
}

// ---------------------------------------------------------------------------------------------
// User geometry
// ---------------------------------------------------------------------------------------------

/// A ray as user geometries see it (single precision, as Embree stores it).
#[derive(Clone, Copy, Debug)]
pub struct UserRay {
    /// Origin.
    pub o: Vec3,
    /// Direction (not necessarily unit).
    pub d: Vec3,
    /// Start of the valid segment.
    pub tnear: f32,
    /// End of the valid segment (the closest hit so far).
    pub tfar: f32,
}

/// A hit reported by a user geometry.
#[derive(Clone, Copy, Debug)]
pub struct UserHit {
    /// Ray parameter, in (tnear, tfar).
    pub t: f32,
    /// Shape-specific coordinates, passed through to the hit.
    pub u: f32,
    /// Shape-specific coordinates, passed through to the hit.
    pub v: f32,
    /// Geometric normal (unnormalised is fine).
    pub ng: Vec3,
}

/// An analytic shape Embree traces through callbacks (one primitive per geometry).
pub trait UserGeometry: Send + Sync + 'static {
    /// Conservative bounds.
    fn bounds(&self) -> Aabb;
    /// The closest hit with t strictly inside (tnear, tfar), if any.
    fn intersect(&self, ray: &UserRay) -> Option<UserHit>;
}

/// Read field `k` of ray `i` from an SOA packet of width `n` (`RTCRayN` layout).
#[inline(always)]
unsafe fn soa_f32(base: *mut c_void, n: usize, k: usize, i: usize) -> *mut f32 {
    // SAFETY: caller guarantees the packet layout.
    unsafe { (base as *mut f32).add(k * n + i) }
}

#[inline(always)]
unsafe fn read_ray(base: *mut c_void, n: usize, i: usize) -> UserRay {
    // SAFETY: RTCRayN: org_x, org_y, org_z, tnear, dir_x, dir_y, dir_z, time, tfar, ...
    unsafe {
        UserRay {
            o: Vec3::new(*soa_f32(base, n, 0, i), *soa_f32(base, n, 1, i), *soa_f32(base, n, 2, i)),
            tnear: *soa_f32(base, n, 3, i),
            d: Vec3::new(*soa_f32(base, n, 4, i), *soa_f32(base, n, 5, i), *soa_f32(base, n, 6, i)),
            tfar: *soa_f32(base, n, 8, i),
        }
    }
}

unsafe extern "C" fn user_bounds<T: UserGeometry>(args: *const RTCBoundsFunctionArguments) {
    // SAFETY: Embree passes valid arguments; the user pointer is our `T`.
    unsafe {
        let args = &*args;
        let geom = &*(args.geometryUserPtr as *const T);
        let b = geom.bounds();
        *args.bounds_o = RTCBounds {
            lower_x: b.min.x,
            lower_y: b.min.y,
            lower_z: b.min.z,
            align0: 0.0,
            upper_x: b.max.x,
            upper_y: b.max.y,
            upper_z: b.max.z,
            align1: 0.0,
        };
    }
}

unsafe extern "C" fn user_intersect<T: UserGeometry>(args: *const RTCIntersectFunctionNArguments) {
    // SAFETY: Embree passes valid arguments and an `RTCRayHitN` packet of width N: the ray
    // occupies 12·N words, followed by the hit (Ng_x, Ng_y, Ng_z, u, v, primID, geomID, instID).
    unsafe {
        let args = &*args;
        let geom = &*(args.geometryUserPtr as *const T);
        let n = args.N as usize;
        let base = args.rayhit;
        let hit_base = (base as *mut f32).add(12 * n) as *mut c_void;
        for i in 0..n {
            if *args.valid.add(i) == 0 {
                continue;
            }
            let ray = read_ray(base, n, i);
            if let Some(h) = geom.intersect(&ray) {
                if h.t > ray.tnear && h.t < ray.tfar {
                    *soa_f32(base, n, 8, i) = h.t;
                    *soa_f32(hit_base, n, 0, i) = h.ng.x;
                    *soa_f32(hit_base, n, 1, i) = h.ng.y;
                    *soa_f32(hit_base, n, 2, i) = h.ng.z;
                    *soa_f32(hit_base, n, 3, i) = h.u;
                    *soa_f32(hit_base, n, 4, i) = h.v;
                    *(soa_f32(hit_base, n, 5, i) as *mut c_uint) = args.primID;
                    *(soa_f32(hit_base, n, 6, i) as *mut c_uint) = args.geomID;
                    *(soa_f32(hit_base, n, 7, i) as *mut c_uint) = (*args.context).instID[0];
                }
            }
        }
    }
}

unsafe extern "C" fn user_occluded<T: UserGeometry>(args: *const RTCOccludedFunctionNArguments) {
    // SAFETY: as in `user_intersect`; an occluded ray gets tfar = -inf.
    unsafe {
        let args = &*args;
        let geom = &*(args.geometryUserPtr as *const T);
        let n = args.N as usize;
        let base = args.ray;
        for i in 0..n {
            if *args.valid.add(i) == 0 {
                continue;
            }
            let ray = read_ray(base, n, i);
            if let Some(h) = geom.intersect(&ray) {
                if h.t > ray.tnear && h.t < ray.tfar {
                    *soa_f32(base, n, 8, i) = f32::NEG_INFINITY;
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Scenes
// ---------------------------------------------------------------------------------------------

/// A raw closest hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawHit {
    /// Ray parameter.
    pub t: f32,
    /// Geometry id (the id given when attaching).
    pub geom_id: u32,
    /// Primitive id within the geometry.
    pub prim_id: u32,
    /// Barycentric u (triangles) or the user geometry's u.
    pub u: f32,
    /// Barycentric v (triangles) or the user geometry's v.
    pub v: f32,
}

type UserData = Box<dyn std::any::Any + Send + Sync>;

/// A scene being assembled; [`SceneBuilder::commit`] turns it into a queryable [`Scene`].
pub struct SceneBuilder {
    raw: NonNull<RTCSceneTy>,
    user: Vec<UserData>,
    device: Device,
}

/// A committed scene, safe to query from many threads.
pub struct Scene {
    raw: NonNull<RTCSceneTy>,
    // Dropped after the scene is released: callbacks can no longer reach the data.
    _user: Vec<UserData>,
    _device: Device,
}

// SAFETY: the builder is only mutated through `&mut self`; Embree objects may move threads.
unsafe impl Send for SceneBuilder {}
// SAFETY: Embree scenes are thread-safe for queries after commit; no method mutates it.
unsafe impl Send for Scene {}
// SAFETY: as above.
unsafe impl Sync for Scene {}

/// A geometry handle released on drop (the scene keeps its own reference once attached).
struct GeomHandle(RTCGeometry);

impl Drop for GeomHandle {
    fn drop(&mut self) {
        // SAFETY: we own one reference.
        unsafe { rtcReleaseGeometry(self.0) };
    }
}

impl SceneBuilder {
    /// A new empty scene on `device`. `robust` selects `RTC_SCENE_FLAG_ROBUST` (watertight
    /// triangle tests, no missed hits along shared edges); the build quality is high.
    pub fn new(device: Device, robust: bool) -> Result<SceneBuilder> {
        // SAFETY: valid device.
        let raw = unsafe { rtcNewScene(device.raw.as_ptr()) };
        let Some(raw) = NonNull::new(raw) else {
            device.check("cannot create a scene")?;
            return Err(Error::msg("Embree: cannot create a scene"));
        };
        // SAFETY: valid scene.
        unsafe {
            rtcSetSceneFlags(raw.as_ptr(), if robust { RTC_SCENE_FLAG_ROBUST } else { RTC_SCENE_FLAG_NONE });
            rtcSetSceneBuildQuality(raw.as_ptr(), RTC_BUILD_QUALITY_HIGH);
        }
        let b = SceneBuilder { raw, user: Vec::new(), device };
        b.device.check("cannot configure a scene")?;
        Ok(b)
    }

    fn new_geometry(&self, kind: c_int) -> Result<GeomHandle> {
        // SAFETY: valid device.
        let g = unsafe { rtcNewGeometry(self.device.raw.as_ptr(), kind) };
        if g.is_null() {
            self.device.check("cannot create a geometry")?;
            return Err(Error::msg("Embree: cannot create a geometry"));
        }
        Ok(GeomHandle(g))
    }

    /// Allocate an Embree buffer of `bytes` bytes plus 16 bytes of padding, filled by `fill`.
    fn new_buffer(&self, bytes: usize, fill: impl FnOnce(*mut u8)) -> Result<RTCBuffer> {
        // SAFETY: valid device.
        let buf = unsafe { rtcNewBuffer(self.device.raw.as_ptr(), bytes + 16) };
        if buf.is_null() {
            self.device.check("cannot allocate a buffer")?;
            return Err(Error::msg("Embree: cannot allocate a buffer"));
        }
        // SAFETY: valid buffer of at least `bytes + 16` bytes.
        let data = unsafe { rtcGetBufferData(buf) } as *mut u8;
        if data.is_null() {
            // SAFETY: we own the reference.
            unsafe { rtcReleaseBuffer(buf) };
            return Err(Error::msg("Embree: buffer has no data"));
        }
        // SAFETY: the padding is zeroed so Embree never reads uninitialised memory.
        unsafe { std::ptr::write_bytes(data.add(bytes), 0, 16) };
        fill(data);
        Ok(buf)
    }

    /// Attach a triangle mesh as geometry `id`. The data is copied into Embree-owned buffers.
    /// The caller guarantees finite positions and in-range indices (checked again here).
    pub fn attach_triangles(&mut self, id: u32, positions: &[Vec3], indices: &[[u32; 3]]) -> Result<()> {
        let nv = positions.len();
        if indices.iter().any(|t| t.iter().any(|&i| i as usize >= nv)) {
            return Err(Error::msg("triangle mesh: vertex index out of range"));
        }
        if positions.iter().any(|p| !p.is_finite()) {
            return Err(Error::msg("triangle mesh: non-finite vertex position"));
        }
        if nv > u32::MAX as usize || indices.len() > u32::MAX as usize {
            return Err(Error::msg("triangle mesh: too many vertices or triangles"));
        }
        let geom = self.new_geometry(RTC_GEOMETRY_TYPE_TRIANGLE)?;
        let vbytes = nv * 12;
        let vbuf = self.new_buffer(vbytes, |dst| {
            // SAFETY: `dst` holds `vbytes` bytes; Vec3 is three packed f32 (repr(C)).
            unsafe { std::ptr::copy_nonoverlapping(positions.as_ptr() as *const u8, dst, vbytes) }
        })?;
        let ibytes = indices.len() * 12;
        let ibuf = match self.new_buffer(ibytes, |dst| {
            // SAFETY: `dst` holds `ibytes` bytes; [u32; 3] is 12 bytes.
            unsafe { std::ptr::copy_nonoverlapping(indices.as_ptr() as *const u8, dst, ibytes) }
        }) {
            Ok(b) => b,
            Err(e) => {
                // SAFETY: we own the reference.
                unsafe { rtcReleaseBuffer(vbuf) };
                return Err(e);
            }
        };
        // SAFETY: valid handles; the geometry retains the buffers, so ours are released.
        unsafe {
            rtcSetGeometryBuffer(geom.0, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, vbuf, 0, 12, nv);
            rtcSetGeometryBuffer(geom.0, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, ibuf, 0, 12, indices.len());
            rtcReleaseBuffer(vbuf);
            rtcReleaseBuffer(ibuf);
            rtcSetGeometryBuildQuality(geom.0, RTC_BUILD_QUALITY_HIGH);
            rtcCommitGeometry(geom.0);
            rtcAttachGeometryByID(self.raw.as_ptr(), geom.0, id);
        }
        self.device.check("cannot attach a triangle mesh")
    }

    /// Attach an analytic shape as geometry `id` (one primitive), traced through callbacks.
    pub fn attach_user<T: UserGeometry>(&mut self, id: u32, shape: T) -> Result<()> {
        let geom = self.new_geometry(RTC_GEOMETRY_TYPE_USER)?;
        let boxed: Box<T> = Box::new(shape);
        let ptr = &*boxed as *const T as *mut c_void;
        self.user.push(boxed);
        // SAFETY: valid geometry; `ptr` stays valid until the scene is released (the box lives
        // in `user`, which the scene drops after releasing the Embree scene).
        unsafe {
            rtcSetGeometryUserPrimitiveCount(geom.0, 1);
            rtcSetGeometryUserData(geom.0, ptr);
            rtcSetGeometryBoundsFunction(geom.0, Some(user_bounds::<T>), ptr);
            rtcSetGeometryIntersectFunction(geom.0, Some(user_intersect::<T>));
            rtcSetGeometryOccludedFunction(geom.0, Some(user_occluded::<T>));
            rtcCommitGeometry(geom.0);
            rtcAttachGeometryByID(self.raw.as_ptr(), geom.0, id);
        }
        self.device.check("cannot attach a user geometry")
    }

    /// Build the BVH.
    pub fn commit(self) -> Result<Scene> {
        // SAFETY: valid scene.
        unsafe { rtcCommitScene(self.raw.as_ptr()) };
        let this = std::mem::ManuallyDrop::new(self);
        // SAFETY: move the fields out of the ManuallyDrop; `this` is never used again.
        let (raw, user, device) = unsafe { (this.raw, std::ptr::read(&this.user), std::ptr::read(&this.device)) };
        let scene = Scene { raw, _user: user, _device: device };
        scene._device.check("cannot build the acceleration structure")?;
        Ok(scene)
    }
}

impl Drop for SceneBuilder {
    fn drop(&mut self) {
        // SAFETY: we own one reference.
        unsafe { rtcReleaseScene(self.raw.as_ptr()) };
    }
}

impl Drop for Scene {
    fn drop(&mut self) {
        // SAFETY: we own one reference.
        unsafe { rtcReleaseScene(self.raw.as_ptr()) };
    }
}

impl Scene {
    /// Closest hit of `o + t·d` for t in (tnear, tfar).
    #[inline]
    pub fn intersect(&self, o: Vec3, d: Vec3, tnear: f32, tfar: f32) -> Option<RawHit> {
        let mut ctx = RTCIntersectContext::new();
        let mut rh = RTCRayHit {
            ray: RTCRay::new(o, d, tnear, tfar),
            hit: RTCHit {
                Ng_x: 0.0,
                Ng_y: 0.0,
                Ng_z: 0.0,
                u: 0.0,
                v: 0.0,
                primID: RTC_INVALID_GEOMETRY_ID,
                geomID: RTC_INVALID_GEOMETRY_ID,
                instID: [RTC_INVALID_GEOMETRY_ID],
            },
        };
        // SAFETY: committed scene; aligned, initialised ray-hit and context on the stack.
        unsafe { rtcIntersect1(self.raw.as_ptr(), &mut ctx, &mut rh) };
        if rh.hit.geomID == RTC_INVALID_GEOMETRY_ID {
            return None;
        }
        Some(RawHit { t: rh.ray.tfar, geom_id: rh.hit.geomID, prim_id: rh.hit.primID, u: rh.hit.u, v: rh.hit.v })
    }

    /// True if anything is hit for t in (tnear, tfar).
    #[inline]
    pub fn occluded(&self, o: Vec3, d: Vec3, tnear: f32, tfar: f32) -> bool {
        let mut ctx = RTCIntersectContext::new();
        let mut ray = RTCRay::new(o, d, tnear, tfar);
        // SAFETY: committed scene; aligned, initialised ray and context on the stack.
        unsafe { rtcOccluded1(self.raw.as_ptr(), &mut ctx, &mut ray) };
        ray.tfar == f32::NEG_INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Ball;
    impl UserGeometry for Ball {
        fn bounds(&self) -> Aabb {
            Aabb { min: Vec3::splat(-1.0), max: Vec3::splat(1.0) }
        }
        fn intersect(&self, r: &UserRay) -> Option<UserHit> {
            // unit sphere, plain quadratic (test only)
            let a = r.d.dot(r.d);
            let b = r.o.dot(r.d);
            let c = r.o.dot(r.o) - 1.0;
            let disc = b * b - a * c;
            if disc < 0.0 {
                return None;
            }
            let s = disc.sqrt();
            for t in [(-b - s) / a, (-b + s) / a] {
                if t > r.tnear && t < r.tfar {
                    return Some(UserHit { t, u: 0.25, v: 0.5, ng: r.o + r.d * t });
                }
            }
            None
        }
    }

    #[test]
    fn triangles_and_user_geometry() {
        let dev = Device::new("").unwrap();
        let mut b = SceneBuilder::new(dev, true).unwrap();
        let pos = [Vec3::new(0.0, 0.0, 5.0), Vec3::new(1.0, 0.0, 5.0), Vec3::new(0.0, 1.0, 5.0)];
        b.attach_triangles(3, &pos, &[[0, 1, 2]]).unwrap();
        b.attach_user(7, Ball).unwrap();
        let s = b.commit().unwrap();
        // triangle at z=5, seen from beyond the ball
        let h = s.intersect(Vec3::new(0.25, 0.5, 2.0), Vec3::Z, 0.0, f32::INFINITY).unwrap();
        assert_eq!((h.geom_id, h.prim_id), (3, 0));
        assert!((h.t - 3.0).abs() < 1e-5);
        assert!((h.u - 0.25).abs() < 1e-5 && (h.v - 0.5).abs() < 1e-5);
        // the ball first
        let h = s.intersect(Vec3::new(0.0, 0.0, -3.0), Vec3::Z, 0.0, f32::INFINITY).unwrap();
        assert_eq!(h.geom_id, 7);
        assert!((h.t - 2.0).abs() < 1e-5);
        assert_eq!((h.u, h.v), (0.25, 0.5));
        // tfar limits
        assert!(s.intersect(Vec3::new(0.0, 0.0, -3.0), Vec3::Z, 0.0, 1.5).is_none());
        assert!(s.occluded(Vec3::new(0.0, 0.0, -3.0), Vec3::Z, 0.0, 2.5));
        assert!(!s.occluded(Vec3::new(0.0, 0.0, -3.0), Vec3::Z, 0.0, 1.5));
        assert!(s.occluded(Vec3::new(0.25, 0.5, 4.0), Vec3::Z, 0.0, 2.0));
        assert!(!s.occluded(Vec3::new(0.25, 0.5, 4.0), -Vec3::Z, 0.0, 2.0));
        // miss
        assert!(s.intersect(Vec3::new(5.0, 5.0, 0.0), Vec3::Z, 0.0, f32::INFINITY).is_none());
    }

    #[test]
    fn invalid_mesh_is_refused() {
        let dev = Device::new("").unwrap();
        let mut b = SceneBuilder::new(dev, false).unwrap();
        let pos = [Vec3::ZERO, Vec3::X, Vec3::Y];
        assert!(b.attach_triangles(0, &pos, &[[0, 1, 3]]).is_err());
        assert!(b.attach_triangles(0, &[Vec3::ZERO, Vec3::X, Vec3::NAN], &[[0, 1, 2]]).is_err());
    }

    #[test]
    fn embree_errors_become_errors() {
        let dev = Device::new("").unwrap();
        let mut b = SceneBuilder::new(dev, false).unwrap();
        let pos = [Vec3::ZERO, Vec3::X, Vec3::Y];
        b.attach_triangles(0, &pos, &[[0, 1, 2]]).unwrap();
        // The same id twice is an Embree "invalid operation".
        let e = b.attach_triangles(0, &pos, &[[0, 1, 2]]).unwrap_err();
        assert!(e.message.starts_with("Embree:"), "{}", e);
    }
}
