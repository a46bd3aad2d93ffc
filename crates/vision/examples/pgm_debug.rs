//! Developer probe: the detection's intermediate results for a binary PGM (P5, 8 bit)
//! (`cargo run --release -p tcpcal-vision --example pgm_debug -- IMAGE.pgm`).
use tcpcal_vision::{GrayImage, detect_with_debug};

fn main() -> Result<(), String> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: pgm_debug IMAGE.pgm")?;
    let data = std::fs::read(&path).map_err(|e| e.to_string())?;
    // Header: P5, width, height, maxval, each separated by white space.
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 && i < data.len() {
        while i < data.len() && data[i].is_ascii_whitespace() {
            i += 1;
        }
        let start = i;
        while i < data.len() && !data[i].is_ascii_whitespace() {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&data[start..i]).into_owned());
    }
    let (w, h): (usize, usize) = match (fields.get(1), fields.get(2)) {
        (Some(w), Some(h)) => (
            w.parse().map_err(|_| "width")?,
            h.parse().map_err(|_| "height")?,
        ),
        _ => return Err("not a PGM".into()),
    };
    let pixels = data.get(i + 1..i + 1 + w * h).ok_or("short PGM")?.to_vec();
    let img = GrayImage::new(w, h, pixels).map_err(|e| e.to_string())?;
    let (r, d) = detect_with_debug(&img);
    println!(
        "result {r:?}\nkind {:?} coarse {:?} block {} points {}",
        d.tip_kind,
        d.coarse_tip,
        d.block,
        d.edge_points.len()
    );
    if std::env::var("PROBE_POINTS").is_ok() {
        for p in &d.edge_points {
            println!("pt {:.2} {:.2}", p.0, p.1);
        }
    }
    Ok(())
}
