//! GigE Vision through Aravis (Debian's libaravis 0.8). The camera is opened by its IP
//! address with `arv_gv_device_new` (unicast to that address only): no discovery
//! broadcast ever leaves the machine.

use std::net::{IpAddr, UdpSocket};

use aravis::prelude::*;
use aravis::{
    AcquisitionMode, Buffer, BufferStatus, Camera, Device, GcAccessMode, GvDevice, PixelFormat,
    Stream,
};
use tcpcal_protocol::image::{Feature, FeatureState, FeatureValue};

use super::settings::{CameraControls, SettingError, flag, number};
use super::{CameraError, CameraSource, Image};

/// GVCP port of a GigE Vision device (only used to pick the local interface address;
/// connecting a UDP socket sends nothing).
const GVCP_PORT: u16 = 3956;
/// Stream buffers queued to Aravis.
const BUFFERS: usize = 4;
/// How long one grab waits for a buffer, microseconds.
const GRAB_TIMEOUT_US: u64 = 2_000_000;

/// A GigE Vision camera streaming mono8.
pub struct GigeCamera {
    address: String,
    camera: Camera,
    stream: Stream,
    size: (u32, u32),
    fps: f64,
}

fn err(address: &str, message: String) -> CameraError {
    CameraError::Device {
        source_name: format!("gige:{address}"),
        message,
    }
}

/// The local address the kernel would use to reach `device` (127.0.0.1 for loopback).
fn interface_for(device: IpAddr) -> Result<IpAddr, String> {
    if device.is_loopback() {
        return Ok(device);
    }
    let bind = if device.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    };
    let s = UdpSocket::bind(bind).map_err(|e| e.to_string())?;
    s.connect((device, GVCP_PORT))
        .map_err(|e| format!("no route to {device}: {e}"))?;
    Ok(s.local_addr().map_err(|e| e.to_string())?.ip())
}

impl GigeCamera {
    /// Opens the camera at `address` (an IP address), mono8, at `fps` when it allows.
    pub fn open(address: &str, fps: f64) -> Result<Self, CameraError> {
        let device_ip: IpAddr = address.parse().map_err(|_| {
            err(address, "give the camera's IP address (gige:192.168.1.20); names would need a discovery broadcast".into())
        })?;
        let local = interface_for(device_ip).map_err(|m| err(address, m))?;
        let iface = gio::InetAddress::from_string(&local.to_string())
            .ok_or_else(|| err(address, format!("bad interface address {local}")))?;
        let dev = gio::InetAddress::from_string(address)
            .ok_or_else(|| err(address, "bad device address".into()))?;
        let device = GvDevice::new(&iface, &dev).map_err(|e| {
            err(
                address,
                format!("no GigE Vision device answers at {address}: {e}"),
            )
        })?;
        let camera = Camera::with_device(&device).map_err(|e| err(address, e.to_string()))?;
        camera
            .set_pixel_format(PixelFormat::MONO_8)
            .map_err(|e| err(address, format!("the camera cannot stream Mono8: {e}")))?;
        let _ = camera.set_acquisition_mode(AcquisitionMode::Continuous);
        if camera.is_frame_rate_available().unwrap_or(false) {
            let _ = camera.set_frame_rate(fps);
        }
        let fps = camera.frame_rate().unwrap_or(fps);
        let (_, _, w, h) = camera.region().map_err(|e| err(address, e.to_string()))?;
        let payload = camera.payload().map_err(|e| err(address, e.to_string()))?;
        let stream = camera
            .create_stream()
            .map_err(|e| err(address, format!("cannot open the stream: {e}")))?;
        for _ in 0..BUFFERS {
            stream.push_buffer(Buffer::new_allocate(payload as usize));
        }
        camera
            .start_acquisition()
            .map_err(|e| err(address, format!("cannot start acquisition: {e}")))?;
        Ok(Self {
            address: address.to_string(),
            camera,
            stream,
            size: (u32::try_from(w).unwrap_or(0), u32::try_from(h).unwrap_or(0)),
            fps,
        })
    }
}

impl Drop for GigeCamera {
    fn drop(&mut self) {
        let _ = self.camera.stop_acquisition();
    }
}

impl CameraSource for GigeCamera {
    fn describe(&self) -> String {
        format!("gige:{}", self.address)
    }
    fn size(&self) -> (u32, u32) {
        self.size
    }
    fn fps(&self) -> f64 {
        self.fps
    }
    fn grab(&mut self) -> Result<Image, CameraError> {
        let buffer = self
            .stream
            .timeout_pop_buffer(GRAB_TIMEOUT_US)
            .ok_or_else(|| {
                err(
                    &self.address,
                    "no frame within 2 s: check the cable, the trigger mode and the packet size"
                        .into(),
                )
            })?;
        let result = if buffer.status() == BufferStatus::Success {
            let width = u32::try_from(buffer.image_width()).unwrap_or(0);
            let height = u32::try_from(buffer.image_height()).unwrap_or(0);
            let mut pixels = buffer.image_data();
            pixels.truncate(width as usize * height as usize);
            if pixels.len() == width as usize * height as usize && width > 0 {
                Ok(Image {
                    width,
                    height,
                    pixels,
                })
            } else {
                Err(err(
                    &self.address,
                    format!("frame of {} bytes for {width}x{height} mono8", pixels.len()),
                ))
            }
        } else {
            Err(err(
                &self.address,
                format!(
                    "incomplete frame ({:?}): lost packets; lower the frame rate or raise the packet delay",
                    buffer.status()
                ),
            ))
        };
        self.stream.push_buffer(buffer);
        result
    }
    fn controls(&mut self) -> Option<&mut dyn CameraControls> {
        Some(self)
    }
}

/// The GenICam names a feature goes by, the standard one first (older cameras, and
/// Aravis' fake camera, name exposure `ExposureTimeAbs` and gain `GainRaw`).
fn names(feature: Feature) -> &'static [&'static str] {
    match feature {
        Feature::ExposureTime => &["ExposureTime", "ExposureTimeAbs"],
        Feature::Gain => &["Gain", "GainRaw"],
        Feature::GammaEnable => &["GammaEnable"],
        Feature::Gamma => &["Gamma"],
        Feature::LutEnable => &["LUTEnable"],
        Feature::BlackLevel => &["BlackLevel", "BlackLevelRaw"],
        Feature::PixelFormat => &["PixelFormat"],
    }
}

/// The value of a feature `name` of `device` and its bounds, read as the kind it is.
fn value_of(
    device: &Device,
    feature: Feature,
    name: &str,
) -> Option<(FeatureValue, Option<(f64, f64)>)> {
    match feature {
        Feature::GammaEnable | Feature::LutEnable => device
            .boolean_feature_value(name)
            .ok()
            .map(|b| (FeatureValue::Flag(b), None)),
        Feature::PixelFormat => device
            .string_feature_value(name)
            .ok()
            .map(|v| (FeatureValue::Name(v.to_string()), None)),
        _ => match device.float_feature_value(name) {
            Ok(x) => Some((
                FeatureValue::Number(x),
                device.float_feature_bounds(name).ok(),
            )),
            Err(_) => device.integer_feature_value(name).ok().map(|x| {
                let bounds = device
                    .integer_feature_bounds(name)
                    .ok()
                    .map(|(a, b)| (a as f64, b as f64));
                (FeatureValue::Number(x as f64), bounds)
            }),
        },
    }
}

impl GigeCamera {
    /// The camera's device and the name it gives `feature`, when it has it.
    fn feature(&self, feature: Feature) -> Option<(Device, &'static str)> {
        let device = self.camera.device()?;
        let name = names(feature)
            .iter()
            .find(|n| device.is_feature_available(n).unwrap_or(false))?;
        Some((device, name))
    }
}

impl CameraControls for GigeCamera {
    fn read(&mut self, feature: Feature) -> FeatureState {
        let Some((device, name)) = self.feature(feature) else {
            return FeatureState::Absent;
        };
        let Some((value, bounds)) = value_of(&device, feature, name) else {
            return FeatureState::Absent;
        };
        match device.feature_access_mode(name) {
            GcAccessMode::Ro => FeatureState::ReadOnly { value },
            _ => FeatureState::Settable {
                value,
                min: bounds.map(|b| b.0),
                max: bounds.map(|b| b.1),
            },
        }
    }

    fn set(&mut self, feature: Feature, value: &FeatureValue) -> Result<(), SettingError> {
        let (device, name) = self.feature(feature).ok_or(SettingError::Absent(feature))?;
        let failed = |e: aravis::glib::Error| SettingError::Device {
            feature,
            message: e.to_string(),
        };
        match feature {
            Feature::GammaEnable | Feature::LutEnable => device
                .set_boolean_feature_value(name, flag(feature, value)?)
                .map_err(failed),
            Feature::PixelFormat => match value {
                // The frames carry 8 bits: another format would need a new frame format.
                FeatureValue::Name(n) if n == "Mono8" => {
                    device.set_string_feature_value(name, n).map_err(failed)
                }
                other => Err(SettingError::BadValue {
                    feature,
                    value: other.clone(),
                    why: "the bridge streams Mono8 frames".into(),
                }),
            },
            _ => {
                let x = number(feature, value)?;
                if device.float_feature_value(name).is_ok() {
                    device.set_float_feature_value(name, x).map_err(failed)
                } else {
                    device
                        .set_integer_feature_value(name, x.round() as i64)
                        .map_err(failed)
                }
            }
        }
    }

    fn pixel_formats(&mut self) -> Vec<String> {
        self.camera
            .dup_available_pixel_formats_as_strings()
            .map(|v| v.iter().map(ToString::to_string).collect())
            .unwrap_or_default()
    }

    fn frames_to_settle(&self) -> usize {
        // The buffers queued were exposed before the change (and one in the camera).
        BUFFERS + 1
    }
}
