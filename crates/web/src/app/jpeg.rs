//! The observers' live view arrives as JPEG frames (issue 27): the browser decodes them
//! natively (`createImageBitmap`), and their pixels go on as any camera frame. One decode
//! at a time; a frame that arrives meanwhile waits, replaced by any newer one.

use std::cell::RefCell;

use tcpcal_protocol::frame::FrameHeader;
use tcpcal_vision::GrayImage;
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_futures::JsFuture;
use web_sys::{Blob, BlobPropertyBag, CanvasRenderingContext2d, HtmlCanvasElement, ImageBitmap};

use super::Shared;
use crate::dom::Level;

/// The decoding in progress and the frame waiting for it.
#[derive(Default)]
struct Decoder {
    busy: bool,
    waiting: Option<(FrameHeader, Vec<u8>)>,
    /// Where the decoded image is drawn to read its pixels back.
    canvas: Option<(HtmlCanvasElement, CanvasRenderingContext2d)>,
}

thread_local! {
    static DECODER: RefCell<Decoder> = RefCell::default();
}

/// Decodes `jpeg`, the payload of a frame with `header`, and gives it to the app as a frame.
pub(super) fn decode(app: &Shared, header: FrameHeader, jpeg: &[u8]) {
    let start = DECODER.with_borrow_mut(|d| {
        if d.busy {
            d.waiting = Some((header, jpeg.to_vec()));
            false
        } else {
            d.busy = true;
            true
        }
    });
    if start {
        spawn(app.clone(), header, jpeg.to_vec());
    }
}

fn spawn(app: Shared, header: FrameHeader, jpeg: Vec<u8>) {
    wasm_bindgen_futures::spawn_local(async move {
        let decoded = to_gray(&header, &jpeg).await;
        // A callback of the browser's, never inside one of the page's own borrows.
        if let Ok(mut a) = app.try_borrow_mut() {
            match decoded {
                Ok(img) => a.frame_arrived(img, &header),
                Err(e) => a.log(Level::Warn, &format!("bad camera frame: {e}")),
            }
        }
        let next = DECODER.with_borrow_mut(|d| {
            let next = d.waiting.take();
            d.busy = next.is_some();
            next
        });
        if let Some((header, jpeg)) = next {
            spawn(app, header, jpeg);
        }
    });
}

/// A 2D context of `width` x `height` that is read back often.
fn canvas(width: u32, height: u32) -> Result<CanvasRenderingContext2d, String> {
    DECODER.with_borrow_mut(|d| {
        if d.canvas.is_none() {
            let doc = web_sys::window()
                .and_then(|w| w.document())
                .ok_or("no document")?;
            let canvas: HtmlCanvasElement = doc
                .create_element("canvas")
                .ok()
                .and_then(|c| c.dyn_into().ok())
                .ok_or("cannot create a canvas")?;
            let options = js_sys::Object::new();
            let _ = js_sys::Reflect::set(&options, &"willReadFrequently".into(), &true.into());
            let ctx = canvas
                .get_context_with_context_options("2d", &options)
                .ok()
                .flatten()
                .and_then(|c| c.dyn_into::<CanvasRenderingContext2d>().ok())
                .ok_or("no 2D canvas")?;
            d.canvas = Some((canvas, ctx));
        }
        let (canvas, ctx) = d.canvas.as_ref().ok_or("no 2D canvas")?;
        if (canvas.width(), canvas.height()) != (width, height) {
            canvas.set_width(width);
            canvas.set_height(height);
        }
        Ok(ctx.clone())
    })
}

fn js_error(what: &str) -> impl Fn(JsValue) -> String + '_ {
    move |e| format!("{what}: {}", e.as_string().unwrap_or_default())
}

/// The JPEG's gray levels, decoded by the browser.
async fn to_gray(header: &FrameHeader, jpeg: &[u8]) -> Result<GrayImage, String> {
    let window = web_sys::window().ok_or("no window")?;
    let parts = js_sys::Array::of1(&js_sys::Uint8Array::from(jpeg));
    let options = BlobPropertyBag::new();
    options.set_type("image/jpeg");
    let blob = Blob::new_with_u8_array_sequence_and_options(&parts, &options)
        .map_err(js_error("cannot hold the JPEG frame"))?;
    let promise = window
        .create_image_bitmap_with_blob(&blob)
        .map_err(js_error("cannot decode the JPEG frame"))?;
    let bitmap: ImageBitmap = JsFuture::from(promise)
        .await
        .map_err(js_error("the browser cannot decode the JPEG frame"))?
        .dyn_into()
        .map_err(js_error("the JPEG frame decoded to no image"))?;
    let (w, h) = (header.width, header.height);
    if (bitmap.width(), bitmap.height()) != (w, h) {
        bitmap.close();
        return Err(format!(
            "the JPEG frame is not {w} x {h} as its header says"
        ));
    }
    let ctx = canvas(w, h)?;
    let drawn = ctx.draw_image_with_image_bitmap(&bitmap, 0.0, 0.0);
    bitmap.close();
    drawn.map_err(js_error("cannot draw the JPEG frame"))?;
    let rgba = ctx
        .get_image_data(0.0, 0.0, f64::from(w), f64::from(h))
        .map_err(js_error("cannot read the JPEG frame back"))?
        .data();
    let gray = rgba.0.chunks_exact(4).map(|px| px[0]).collect();
    GrayImage::new(w as usize, h as usize, gray).map_err(|e| e.to_string())
}
