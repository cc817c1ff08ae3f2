//! Pictures of an episode: a cart-pole drawn frame by frame as an animated GIF, at CartPole's
//! 50 frames per second (its `tau` is 0.02 s; a GIF counts delays in hundredths).
//!
//! The scene is Gymnasium's `render_mode="rgb_array"` one: 600 × 400 pixels, the track 4.8 m
//! wide (±2.4, where an episode terminates), 125 px per metre, a 50 × 30 px cart, a pole of
//! 10 × 125 px (its full length, 1 m) hinged at the cart's top; with a caption of the step, the
//! return so far and the action taken. The cart and the text are drawn without anti-aliasing in
//! the palette's base colours; the pole and its axle are anti-aliased, and their edge pixels
//! take the nearest of a few blends the palette holds, so the GIF needs no colour quantisation.

use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Transform};

use crate::plot::draw_text;

/// One frame: the state drawn and what the caption says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Cart position (m).
    pub x: f64,
    /// Pole angle (rad, 0 upright, positive clockwise as Gymnasium draws it).
    pub theta: f64,
    /// Steps taken before this frame (0 at the reset).
    pub step: u32,
    /// Return so far.
    pub total: f32,
    /// The action about to be taken (0 push left, 1 push right), none on the last frame.
    pub action: Option<u8>,
}

/// Width of a frame in pixels.
pub const WIDTH: u32 = 600;
/// Height of a frame in pixels.
pub const HEIGHT: u32 = 400;
/// Pixels per metre: the 4.8 m track across the frame.
const SCALE: f64 = WIDTH as f64 / 4.8;
/// Hundredths of a second per frame: CartPole's 0.02 s step.
const DELAY: u16 = 2;

/// The palette: every colour a frame holds, by index.
const PALETTE: [(u8, u8, u8); 6] = [
    (255, 255, 255), // background
    (0, 0, 0),       // track, cart, text
    (202, 152, 101), // pole (Gymnasium's)
    (129, 132, 203), // axle (Gymnasium's)
    (150, 150, 150), // the termination bounds, the caption's second line
    (200, 40, 40),   // the last frame's note when the episode terminated
];

/// Blends between each anti-aliased shape's colour and what it is drawn over.
const BLENDS: usize = 7;

/// The whole palette: the base colours, then the pole's colour over the background and the
/// axle's over the cart, at `BLENDS` levels each.
fn palette() -> Vec<(u8, u8, u8)> {
    let mix = |a: (u8, u8, u8), b: (u8, u8, u8), t: f64| {
        let m = |x: u8, y: u8| (f64::from(x) * (1.0 - t) + f64::from(y) * t).round() as u8;
        (m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
    };
    let mut all = PALETTE.to_vec();
    for (over, shape) in [(PALETTE[0], PALETTE[2]), (PALETTE[1], PALETTE[3])] {
        for k in 1..=BLENDS {
            all.push(mix(over, shape, k as f64 / (BLENDS + 1) as f64));
        }
    }
    all
}

fn color(index: usize) -> Color {
    let (r, g, b) = PALETTE[index];
    Color::from_rgba8(r, g, b, 255)
}

fn paint(index: usize) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(color(index));
    p.anti_alias = false;
    p
}

fn smooth_paint(index: usize) -> Paint<'static> {
    let mut p = paint(index);
    p.anti_alias = true;
    p
}

fn rect(pixmap: &mut Pixmap, x: f64, y: f64, w: f64, h: f64, index: usize) {
    if let Some(r) = Rect::from_xywh(x as f32, y as f32, w as f32, h as f32) {
        pixmap.fill_rect(r, &paint(index), Transform::identity(), None);
    }
}

/// Draws `frame` of an episode of `total_steps` steps, titled `title`.
fn draw(frame: &Frame, title: &str, terminated_at: Option<u32>) -> anyhow::Result<Pixmap> {
    let mut pixmap = Pixmap::new(WIDTH, HEIGHT).ok_or_else(|| anyhow::anyhow!("no pixmap"))?;
    pixmap.fill(color(0));
    let (w, h) = (f64::from(WIDTH), f64::from(HEIGHT));
    // Gymnasium draws the cart's top at 100 px above the bottom (its y axis points up).
    let track_y = h - 100.0;
    rect(&mut pixmap, 0.0, track_y, w, 1.0, 1);
    for bound in [-2.4, 2.4] {
        let bx = w / 2.0 + bound * SCALE;
        rect(
            &mut pixmap,
            bx.clamp(0.0, w - 2.0),
            track_y - 60.0,
            2.0,
            70.0,
            4,
        );
    }
    let cart_x = w / 2.0 + frame.x * SCALE;
    let (cart_w, cart_h) = (50.0, 30.0);
    rect(
        &mut pixmap,
        cart_x - cart_w / 2.0,
        track_y - cart_h / 2.0,
        cart_w,
        cart_h,
        1,
    );
    // The pole: a 10 px wide, 125 px long bar from the axle, turned by theta.
    let axle_y = track_y - cart_h / 4.0;
    let (pole_w, pole_len) = (10.0, SCALE);
    let (sin, cos) = frame.theta.sin_cos();
    let corners = [
        (-pole_w / 2.0, 0.0),
        (pole_w / 2.0, 0.0),
        (pole_w / 2.0, pole_len),
        (-pole_w / 2.0, pole_len),
    ];
    let mut pb = PathBuilder::new();
    for (k, (px, py)) in corners.iter().enumerate() {
        // Up the screen is -y; a positive angle leans the pole to the right.
        let sx = cart_x + px * cos + py * sin;
        let sy = axle_y + px * sin - py * cos;
        if k == 0 {
            pb.move_to(sx as f32, sy as f32);
        } else {
            pb.line_to(sx as f32, sy as f32);
        }
    }
    pb.close();
    if let Some(path) = pb.finish() {
        pixmap.fill_path(
            &path,
            &smooth_paint(2),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
    if let Some(circle) = PathBuilder::from_circle(cart_x as f32, axle_y as f32, 5.0) {
        pixmap.fill_path(
            &circle,
            &smooth_paint(3),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
    draw_text(&mut pixmap, title, 12.0, 22.0, 1.5, color(1));
    let action = match frame.action {
        Some(0) => "  push left",
        Some(_) => "  push right",
        None => "",
    };
    let caption = format!("step {:3}  return {:5.1}{action}", frame.step, frame.total);
    draw_text(&mut pixmap, &caption, 12.0, 46.0, 1.5, color(1));
    draw_text(
        &mut pixmap,
        &format!(
            "x {:+.3} m  theta {:+.2} deg",
            frame.x,
            frame.theta.to_degrees()
        ),
        12.0,
        66.0,
        1.0,
        color(4),
    );
    if frame.action.is_none() {
        let (note, index) = match terminated_at {
            Some(step) => (format!("terminated after {step} steps"), 5),
            None => (format!("{} steps: the time limit", frame.step), 1),
        };
        draw_text(&mut pixmap, &note, 12.0, h - 40.0, 1.5, color(index));
    }
    Ok(pixmap)
}

/// The palette index of every pixel of `pixmap`: the nearest colour of `palette` (the exact one
/// for everything drawn without anti-aliasing).
fn indexed(pixmap: &Pixmap, palette: &[(u8, u8, u8)]) -> Vec<u8> {
    let nearest = |rgb: (u8, u8, u8)| {
        let d = |a: u8, b: u8| (i32::from(a) - i32::from(b)).pow(2);
        palette
            .iter()
            .enumerate()
            .min_by_key(|(_, c)| d(rgb.0, c.0) + d(rgb.1, c.1) + d(rgb.2, c.2))
            .map_or(0, |(i, _)| i as u8)
    };
    // Pixels come in runs of one colour (the background, mostly): look up a colour once a run.
    let mut last = ((255, 255, 255), 0u8);
    pixmap
        .pixels()
        .iter()
        .map(|p| {
            let rgb = (p.red(), p.green(), p.blue());
            if rgb != last.0 {
                last = (rgb, nearest(rgb));
            }
            last.1
        })
        .collect()
}

/// The smallest rectangle `(left, top, width, height)` holding every pixel where `after`
/// differs from `before` (frames of `WIDTH × HEIGHT` palette indices); `None` when none does.
fn changed(before: &[u8], after: &[u8]) -> Option<(u16, u16, u16, u16)> {
    let w = WIDTH as usize;
    let rows: Vec<usize> = (0..HEIGHT as usize)
        .filter(|y| before[y * w..(y + 1) * w] != after[y * w..(y + 1) * w])
        .collect();
    let (first, last) = (*rows.first()?, *rows.last()?);
    let mut lo = w;
    let mut hi = 0;
    for y in first..=last {
        let (b, a) = (&before[y * w..(y + 1) * w], &after[y * w..(y + 1) * w]);
        if let Some(x) = (0..w).find(|&x| b[x] != a[x]) {
            lo = lo.min(x);
            hi = hi.max((0..w).rev().find(|&x| b[x] != a[x]).unwrap_or(x));
        }
    }
    Some((
        lo as u16,
        first as u16,
        (hi - lo + 1) as u16,
        (last - first + 1) as u16,
    ))
}

/// The episodes' frames as one animated GIF (looping), each episode after the other; `terminated`
/// says for each whether it ended by termination (rather than the time limit).
pub fn gif(episodes: &[(Vec<Frame>, bool)], title: &str) -> anyhow::Result<Vec<u8>> {
    let colours = palette();
    let flat: Vec<u8> = colours.iter().flat_map(|&(r, g, b)| [r, g, b]).collect();
    let mut out = Vec::new();
    {
        let mut encoder = gif::Encoder::new(&mut out, WIDTH as u16, HEIGHT as u16, &flat)?;
        encoder.set_repeat(gif::Repeat::Infinite)?;
        let mut previous: Option<Vec<u8>> = None;
        for (k, (frames, terminated)) in episodes.iter().enumerate() {
            let last_step = frames.last().map_or(0, |f| f.step);
            let title = if episodes.len() > 1 {
                format!("{title}, episode {}", k + 1)
            } else {
                title.to_owned()
            };
            for (i, frame) in frames.iter().enumerate() {
                let terminated_at = terminated.then_some(last_step);
                let pixmap = draw(frame, &title, terminated_at)?;
                let pixels = indexed(&pixmap, &colours);
                // Only the rectangle that changed since the last frame is stored (each frame is
                // kept on screen under the next: `DisposalMethod::Keep`).
                let (left, top, width, height) = match &previous {
                    Some(before) => changed(before, &pixels).unwrap_or((0, 0, 1, 1)),
                    None => (0, 0, WIDTH as u16, HEIGHT as u16),
                };
                let mut sub = Vec::with_capacity(usize::from(width) * usize::from(height));
                for y in top..top + height {
                    let row = usize::from(y) * WIDTH as usize;
                    sub.extend_from_slice(
                        &pixels[row + usize::from(left)..row + usize::from(left + width)],
                    );
                }
                let mut f = gif::Frame::from_indexed_pixels(width, height, sub, None);
                (f.left, f.top) = (left, top);
                f.dispose = gif::DisposalMethod::Keep;
                // The last frame of an episode stays a second, so its end can be read.
                f.delay = if i + 1 == frames.len() { 100 } else { DELAY };
                encoder.write_frame(&f)?;
                previous = Some(pixels);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(n: u32) -> Vec<Frame> {
        (0..=n)
            .map(|step| Frame {
                x: -0.5 + f64::from(step) * 0.1,
                theta: 0.05 * f64::from(step),
                step,
                total: step as f32,
                action: (step < n).then_some((step % 2) as u8),
            })
            .collect()
    }

    #[test]
    fn the_cart_and_pole_are_where_the_state_says() {
        let f = Frame {
            x: 1.0,
            theta: 0.0,
            step: 0,
            total: 0.0,
            action: Some(1),
        };
        let p = draw(&f, "t", None).expect("draw");
        let at = |x: u32, y: u32| {
            let px = p.pixel(x, y).expect("inside");
            (px.red(), px.green(), px.blue())
        };
        // The cart's centre, 1 m right of the middle: 300 + 125 px; the cart spans y 285..315.
        assert_eq!(at(425, 300), PALETTE[1]);
        // Upright pole above the axle (y ≈ 292), 125 px long: its middle at y ≈ 230.
        assert_eq!(at(425, 230), PALETTE[2]);
        assert_eq!(at(445, 230), PALETTE[0], "nothing beside the pole");
        // Leaning right by 30 degrees: the pole's tip is to the right of the cart.
        let lean = Frame {
            theta: 30f64.to_radians(),
            ..f
        };
        let p = draw(&lean, "t", None).expect("draw");
        let tip = (425.0 + 120.0 * 0.5, 292.5 - 120.0 * 0.866);
        let px = p.pixel(tip.0 as u32, tip.1 as u32).expect("inside");
        assert_eq!((px.red(), px.green(), px.blue()), PALETTE[2]);
    }

    #[test]
    fn the_frames_put_together_are_the_drawn_ones() {
        let episode = frames(6);
        let bytes = gif(&[(episode.clone(), true)], "t").expect("gif");
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::Indexed);
        let mut decoder = options.read_info(bytes.as_slice()).expect("decodes");
        let colours = palette();
        let mut screen = vec![0u8; (WIDTH * HEIGHT) as usize];
        let mut k = 0;
        while let Some(f) = decoder.read_next_frame().expect("a frame") {
            for y in 0..usize::from(f.height) {
                for x in 0..usize::from(f.width) {
                    let at = (usize::from(f.top) + y) * WIDTH as usize + usize::from(f.left) + x;
                    screen[at] = f.buffer[y * usize::from(f.width) + x];
                }
            }
            let drawn = draw(&episode[k], "t", Some(6)).expect("draw");
            assert!(screen == indexed(&drawn, &colours), "frame {k} differs");
            k += 1;
        }
        assert_eq!(k, episode.len());
    }

    #[test]
    fn the_changed_rectangle_bounds_every_difference() {
        let before = vec![0u8; (WIDTH * HEIGHT) as usize];
        assert_eq!(changed(&before, &before), None);
        let mut after = before.clone();
        after[10 * WIDTH as usize + 20] = 1;
        after[30 * WIDTH as usize + 5] = 2;
        assert_eq!(changed(&before, &after), Some((5, 10, 16, 21)));
    }

    #[test]
    fn a_gif_has_a_frame_per_state_at_fifty_per_second() {
        let bytes = gif(&[(frames(5), true), (frames(3), false)], "test").expect("gif");
        assert_eq!(&bytes[..6], b"GIF89a");
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::Indexed);
        let mut decoder = options.read_info(bytes.as_slice()).expect("decodes");
        let mut delays = Vec::new();
        let mut sizes = Vec::new();
        while let Some(frame) = decoder.read_next_frame().expect("a frame") {
            sizes.push((frame.width, frame.height));
            delays.push(frame.delay);
        }
        assert_eq!(sizes[0], (600, 400), "the first frame is whole");
        assert!(
            sizes[1..].iter().all(|&(w, h)| w <= 600 && h < 400),
            "later frames hold what changed: {sizes:?}"
        );
        assert_eq!(delays.len(), 6 + 4);
        assert_eq!(delays[0], 2, "0.02 s a frame");
        assert_eq!(
            (delays[5], delays[9]),
            (100, 100),
            "each episode's end held"
        );
    }
}
