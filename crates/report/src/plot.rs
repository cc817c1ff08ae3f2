//! Learning-curve figures as SVG and PNG, with no system library.
//!
//! One [`Chart`] description renders to both: SVG as text (any viewer), PNG rasterised with
//! tiny-skia (anti-aliased paths) and text drawn from the public-domain 8×8 bitmap font of
//! `font8x8`, scaled ×2 — so the PNG needs no font file and no system library.

use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// One curve with its band.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Line and band colour.
    pub color: (u8, u8, u8),
    /// The curve.
    pub mean: Vec<f64>,
    /// Lower edge of the band.
    pub low: Vec<f64>,
    /// Upper edge of the band.
    pub high: Vec<f64>,
}

/// A figure of learning curves.
#[derive(Debug, Clone)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Bottom of the y axis (0 for CartPole; below zero for envs whose returns are).
    pub y_min: f64,
    /// Top of the y axis.
    pub y_max: f64,
    /// A horizontal reference line (value, label), e.g. the solved threshold.
    pub reference: Option<(f64, String)>,
    /// The curves.
    pub series: Vec<Series>,
}

/// The grey of a reference line.
const REFERENCE_GREY: (u8, u8, u8) = (110, 110, 110);

/// A palette that stays distinguishable for up to seven curves.
pub const PALETTE: [(u8, u8, u8); 7] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
];

const WIDTH: f64 = 960.0;
const HEIGHT: f64 = 560.0;
const LEFT: f64 = 80.0;
const RIGHT: f64 = 230.0;
const TOP: f64 = 50.0;
const BOTTOM: f64 = 70.0;

struct Frame {
    x_max: f64,
    y_min: f64,
    y_max: f64,
}

impl Frame {
    fn of(chart: &Chart) -> Self {
        let n = chart
            .series
            .iter()
            .map(|s| s.mean.len())
            .max()
            .unwrap_or(1)
            .max(2);
        Self {
            // The axis ends at the episode count, so a 500-episode run shows its 500 tick.
            x_max: n as f64,
            y_min: chart.y_min,
            y_max: chart.y_max.max(chart.y_min + 1.0),
        }
    }

    fn x(&self, i: f64) -> f64 {
        LEFT + i / self.x_max * (WIDTH - LEFT - RIGHT)
    }

    fn y(&self, v: f64) -> f64 {
        let v = v.clamp(self.y_min, self.y_max);
        HEIGHT - BOTTOM - (v - self.y_min) / (self.y_max - self.y_min) * (HEIGHT - TOP - BOTTOM)
    }

    fn x_ticks(&self) -> Vec<f64> {
        let step = nice_step(self.x_max, 6);
        (0..)
            .map(|k| k as f64 * step)
            .take_while(|&t| t <= self.x_max + 1e-9)
            .collect()
    }

    fn y_ticks(&self) -> Vec<f64> {
        let step = nice_step(self.y_max - self.y_min, 6);
        let first = (self.y_min / step).ceil() * step;
        (0..)
            .map(|k| first + k as f64 * step)
            .take_while(|&t| t <= self.y_max + 1e-9)
            .collect()
    }
}

fn nice_step(range: f64, target: usize) -> f64 {
    let raw = range / target as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let mantissa = raw / magnitude;
    let nice = if mantissa <= 1.0 {
        1.0
    } else if mantissa <= 2.0 {
        2.0
    } else if mantissa <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The chart as an SVG document.
pub fn render_svg(chart: &Chart) -> String {
    let f = Frame::of(chart);
    let mut s = String::new();
    s.push_str(&format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{HEIGHT}\" viewBox=\"0 0 {WIDTH} {HEIGHT}\" font-family=\"sans-serif\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    ));
    s.push_str(&format!(
        "<text x=\"{}\" y=\"30\" font-size=\"18\" text-anchor=\"middle\">{}</text>\n",
        WIDTH / 2.0,
        escape(&chart.title)
    ));
    for t in f.y_ticks() {
        let y = f.y(t);
        s.push_str(&format!(
            "<line x1=\"{LEFT}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#dddddd\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"13\" text-anchor=\"end\">{t}</text>\n",
            WIDTH - RIGHT,
            LEFT - 8.0,
            y + 4.0
        ));
    }
    for t in f.x_ticks() {
        let x = f.x(t);
        s.push_str(&format!(
            "<line x1=\"{x:.1}\" y1=\"{TOP}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#eeeeee\"/>\n<text x=\"{x:.1}\" y=\"{:.1}\" font-size=\"13\" text-anchor=\"middle\">{t}</text>\n",
            HEIGHT - BOTTOM,
            HEIGHT - BOTTOM + 20.0
        ));
    }
    s.push_str(&format!(
        "<rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"black\"/>\n",
        WIDTH - LEFT - RIGHT,
        HEIGHT - TOP - BOTTOM
    ));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"14\" text-anchor=\"middle\">{}</text>\n",
        (LEFT + WIDTH - RIGHT) / 2.0,
        HEIGHT - 20.0,
        escape(&chart.x_label)
    ));
    s.push_str(&format!(
        "<text x=\"20\" y=\"{:.1}\" font-size=\"14\" text-anchor=\"middle\" transform=\"rotate(-90 20 {:.1})\">{}</text>\n",
        (TOP + HEIGHT - BOTTOM) / 2.0,
        (TOP + HEIGHT - BOTTOM) / 2.0,
        escape(&chart.y_label)
    ));
    if let Some((value, label)) = &chart.reference {
        let y = f.y(*value);
        let (r, g, b) = REFERENCE_GREY;
        s.push_str(&format!(
            "<line x1=\"{LEFT}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"rgb({r},{g},{b})\" stroke-width=\"1.5\" stroke-dasharray=\"6 4\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\" text-anchor=\"end\" fill=\"rgb({r},{g},{b})\">{}</text>\n",
            WIDTH - RIGHT,
            WIDTH - RIGHT - 6.0,
            y - 6.0,
            escape(label)
        ));
    }
    for (k, series) in chart.series.iter().enumerate() {
        let (r, g, b) = series.color;
        let mut band = String::new();
        for (i, v) in series.high.iter().enumerate() {
            band.push_str(&format!("{:.1},{:.1} ", f.x(i as f64), f.y(*v)));
        }
        for (i, v) in series.low.iter().enumerate().rev() {
            band.push_str(&format!("{:.1},{:.1} ", f.x(i as f64), f.y(*v)));
        }
        s.push_str(&format!(
            "<polygon points=\"{}\" fill=\"rgb({r},{g},{b})\" fill-opacity=\"0.15\" stroke=\"none\"/>\n",
            band.trim_end()
        ));
        let line: Vec<String> = series
            .mean
            .iter()
            .enumerate()
            .map(|(i, v)| format!("{:.1},{:.1}", f.x(i as f64), f.y(*v)))
            .collect();
        s.push_str(&format!(
            "<polyline points=\"{}\" fill=\"none\" stroke=\"rgb({r},{g},{b})\" stroke-width=\"2\"/>\n",
            line.join(" ")
        ));
        let ly = TOP + 20.0 + k as f64 * 24.0;
        let lx = WIDTH - RIGHT + 20.0;
        s.push_str(&format!(
            "<line x1=\"{lx}\" y1=\"{ly}\" x2=\"{}\" y2=\"{ly}\" stroke=\"rgb({r},{g},{b})\" stroke-width=\"3\"/>\n<text x=\"{}\" y=\"{}\" font-size=\"13\">{}</text>\n",
            lx + 24.0,
            lx + 32.0,
            ly + 4.0,
            escape(&series.label)
        ));
    }
    s.push_str("</svg>\n");
    s
}

/// Text in the 8×8 bitmap font, scaled, with its left edge at `x` and its vertical centre at `y`.
/// Draws `text` with its left edge at `x`, centred on `y`, 8 × 8 pixels a character at `scale` 1.
pub(crate) fn draw_text(pixmap: &mut Pixmap, text: &str, x: f64, y: f64, scale: f64, color: Color) {
    let mut paint = Paint::default();
    paint.set_color(color);
    paint.anti_alias = false;
    let top = y - 4.0 * scale;
    for (k, ch) in text.chars().enumerate() {
        let code = if ch.is_ascii() {
            ch as usize
        } else {
            '?' as usize
        };
        let rows = font8x8::legacy::BASIC_LEGACY[code];
        let left = x + k as f64 * 8.0 * scale;
        for (row, bits) in rows.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0
                    && let Some(rect) = Rect::from_xywh(
                        (left + col as f64 * scale) as f32,
                        (top + row as f64 * scale) as f32,
                        scale as f32,
                        scale as f32,
                    )
                {
                    pixmap.fill_rect(rect, &paint, Transform::identity(), None);
                }
            }
        }
    }
}

fn text_width(text: &str, scale: f64) -> f64 {
    text.chars().count() as f64 * 8.0 * scale
}

fn stroke_line(pixmap: &mut Pixmap, points: &[(f64, f64)], color: Color, width: f32) {
    let mut pb = PathBuilder::new();
    for (i, &(x, y)) in points.iter().enumerate() {
        if i == 0 {
            pb.move_to(x as f32, y as f32);
        } else {
            pb.line_to(x as f32, y as f32);
        }
    }
    if let Some(path) = pb.finish() {
        let mut paint = Paint::default();
        paint.set_color(color);
        let stroke = Stroke {
            width,
            ..Stroke::default()
        };
        pixmap.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
    }
}

/// The chart as PNG bytes.
pub fn render_png(chart: &Chart) -> anyhow::Result<Vec<u8>> {
    let f = Frame::of(chart);
    let mut pixmap = Pixmap::new(WIDTH as u32, HEIGHT as u32)
        .ok_or_else(|| anyhow::anyhow!("cannot allocate the image"))?;
    pixmap.fill(Color::WHITE);
    let black = Color::BLACK;
    let grid = Color::from_rgba8(221, 221, 221, 255);
    for t in f.y_ticks() {
        let y = f.y(t);
        stroke_line(&mut pixmap, &[(LEFT, y), (WIDTH - RIGHT, y)], grid, 1.0);
        let label = format!("{t}");
        draw_text(
            &mut pixmap,
            &label,
            LEFT - 8.0 - text_width(&label, 1.5),
            y,
            1.5,
            black,
        );
    }
    for t in f.x_ticks() {
        let x = f.x(t);
        stroke_line(
            &mut pixmap,
            &[(x, TOP), (x, HEIGHT - BOTTOM)],
            Color::from_rgba8(238, 238, 238, 255),
            1.0,
        );
        let label = format!("{t}");
        draw_text(
            &mut pixmap,
            &label,
            x - text_width(&label, 1.5) / 2.0,
            HEIGHT - BOTTOM + 16.0,
            1.5,
            black,
        );
    }
    for series in &chart.series {
        let (r, g, b) = series.color;
        let mut pb = PathBuilder::new();
        for (i, v) in series.high.iter().enumerate() {
            let (x, y) = (f.x(i as f64) as f32, f.y(*v) as f32);
            if i == 0 {
                pb.move_to(x, y);
            } else {
                pb.line_to(x, y);
            }
        }
        for (i, v) in series.low.iter().enumerate().rev() {
            pb.line_to(f.x(i as f64) as f32, f.y(*v) as f32);
        }
        pb.close();
        if let Some(path) = pb.finish() {
            let mut paint = Paint::default();
            paint.set_color(Color::from_rgba8(r, g, b, 40));
            pixmap.fill_path(
                &path,
                &paint,
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }
    if let Some((value, label)) = &chart.reference {
        let y = f.y(*value);
        let (r, g, b) = REFERENCE_GREY;
        let grey = Color::from_rgba8(r, g, b, 255);
        // Dashed: 6 px drawn, 4 px left out.
        let mut x = LEFT;
        while x < WIDTH - RIGHT {
            let end = (x + 6.0).min(WIDTH - RIGHT);
            stroke_line(&mut pixmap, &[(x, y), (end, y)], grey, 1.5);
            x += 10.0;
        }
        let width = text_width(label, 1.0);
        draw_text(
            &mut pixmap,
            label,
            WIDTH - RIGHT - 6.0 - width,
            y - 8.0,
            1.0,
            grey,
        );
    }
    for (k, series) in chart.series.iter().enumerate() {
        let (r, g, b) = series.color;
        let color = Color::from_rgba8(r, g, b, 255);
        let points: Vec<(f64, f64)> = series
            .mean
            .iter()
            .enumerate()
            .map(|(i, v)| (f.x(i as f64), f.y(*v)))
            .collect();
        stroke_line(&mut pixmap, &points, color, 2.0);
        let ly = TOP + 20.0 + k as f64 * 24.0;
        let lx = WIDTH - RIGHT + 20.0;
        stroke_line(&mut pixmap, &[(lx, ly), (lx + 24.0, ly)], color, 3.0);
        draw_text(&mut pixmap, &series.label, lx + 32.0, ly, 1.5, black);
    }
    let frame = [
        (LEFT, TOP),
        (WIDTH - RIGHT, TOP),
        (WIDTH - RIGHT, HEIGHT - BOTTOM),
        (LEFT, HEIGHT - BOTTOM),
        (LEFT, TOP),
    ];
    stroke_line(&mut pixmap, &frame, black, 1.0);
    // The title is centred on the image and shrinks to fit.
    let title_scale = if text_width(&chart.title, 2.0) <= WIDTH - 20.0 {
        2.0
    } else {
        1.5
    };
    draw_text(
        &mut pixmap,
        &chart.title,
        ((WIDTH - text_width(&chart.title, title_scale)) / 2.0).max(4.0),
        28.0,
        title_scale,
        black,
    );
    draw_text(
        &mut pixmap,
        &chart.x_label,
        (LEFT + WIDTH - RIGHT - text_width(&chart.x_label, 1.5)) / 2.0,
        HEIGHT - 22.0,
        1.5,
        black,
    );
    // The y label reads top to bottom, one character per line, left of the tick labels.
    let y_chars: Vec<char> = chart.y_label.chars().collect();
    let y_start = (TOP + HEIGHT - BOTTOM) / 2.0 - y_chars.len() as f64 * 6.0;
    for (k, ch) in y_chars.iter().enumerate() {
        draw_text(
            &mut pixmap,
            &ch.to_string(),
            8.0,
            y_start + k as f64 * 12.0,
            1.5,
            black,
        );
    }
    pixmap
        .encode_png()
        .map_err(|e| anyhow::anyhow!("encoding the PNG: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chart() -> Chart {
        let mean: Vec<f64> = (0..100).map(|i| (i * 5) as f64).collect();
        Chart {
            title: "Test <chart>".to_owned(),
            x_label: "episode".to_owned(),
            y_label: "return".to_owned(),
            y_min: 0.0,
            y_max: 500.0,
            reference: Some((475.0, "solved (475)".to_owned())),
            series: vec![Series {
                label: "DQN".to_owned(),
                color: PALETTE[0],
                low: mean.iter().map(|v| v - 20.0).collect(),
                high: mean.iter().map(|v| v + 20.0).collect(),
                mean,
            }],
        }
    }

    #[test]
    fn svg_is_a_document_with_the_curve_and_escaped_text() {
        let svg = render_svg(&chart());
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("<polyline") && svg.contains("Test &lt;chart&gt;"));
        assert!(svg.contains("stroke-dasharray") && svg.contains("solved (475)"));
    }

    #[test]
    fn png_has_the_signature_and_coloured_pixels() {
        let bytes = render_png(&chart()).expect("png");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let pixmap = Pixmap::decode_png(&bytes).expect("decodes");
        let blue = pixmap
            .pixels()
            .iter()
            .filter(|p| p.blue() > 150 && p.red() < 80)
            .count();
        assert!(blue > 200, "the curve is drawn: {blue} blue pixels");
        // The reference line: grey pixels along its row, left of where the curve reaches it.
        let c = chart();
        let row = Frame::of(&c).y(475.0).round() as u32;
        let grey = (LEFT as u32 + 2..LEFT as u32 + 200)
            .filter(|&x| {
                let p = pixmap.pixel(x, row).expect("inside");
                p.red() == p.green() && p.green() == p.blue() && p.red() < 200
            })
            .count();
        assert!(grey > 60, "a dashed line at 475: {grey} grey pixels");
    }

    #[test]
    fn an_axis_below_zero_maps_its_ends_and_ticks_inside() {
        let c = Chart {
            y_min: -500.0,
            y_max: 0.0,
            ..chart()
        };
        let f = Frame::of(&c);
        assert_eq!(f.y(-500.0), HEIGHT - BOTTOM);
        assert_eq!(f.y(0.0), TOP);
        let ticks = f.y_ticks();
        assert_eq!(ticks.first(), Some(&-500.0));
        assert_eq!(ticks.last(), Some(&0.0));
    }
}
