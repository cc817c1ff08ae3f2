//! Pictures of an episode: any env's states drawn frame by frame as an animated GIF, at the rate
//! of Gymnasium's renderer (`render_fps`: CartPole 50, Acrobot 15, MountainCar 30 frames per
//! second; a GIF counts delays in hundredths, so 50, 14.3 and 33.3).
//!
//! Each scene is laid out as Gymnasium's `render_mode="rgb_array"` one, in a 600 × 400 frame:
//! - CartPole: the track 4.8 m wide (±2.4, where an episode terminates), 125 px per metre, a
//!   50 × 30 px cart, a pole of 10 × 125 px (its full length, 1 m) hinged at the cart's top;
//! - Acrobot: two 1 m links from the fixed pivot (θ1 = θ2 = 0 hangs straight down), the line the
//!   tip must rise above 1 m over the pivot, 2.2 m of room each way;
//! - MountainCar: the hill `0.45 sin(3x) + 0.55` over x in [−1.2, 0.6], the flag at 0.5, a
//!   40 × 20 px car tilted with the slope; MountainCarContinuous the same with its flag at 0.45;
//! - Pendulum: a 1 m rod from the pivot at the frame's centre (θ = 0 upright), 2.2 m of room each
//!   way, as Gymnasium's renderer (30 frames per second for both continuous envs).
//!
//! With a caption of the step, the return so far and the action taken. Everything is drawn
//! without anti-aliasing in the palette's base colours, but CartPole's pole and axle, whose edge
//! pixels take the nearest of a few blends the palette holds: the GIF needs no colour
//! quantisation.

use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use crate::plot::draw_text;

/// What a frame shows of an env's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scene {
    /// CartPole-v1.
    CartPole {
        /// Cart position (m).
        x: f64,
        /// Pole angle (rad, 0 upright, positive clockwise as Gymnasium draws it).
        theta: f64,
    },
    /// Acrobot-v1.
    Acrobot {
        /// First link's angle from hanging down (rad).
        theta1: f64,
        /// Second link's angle relative to the first (rad).
        theta2: f64,
    },
    /// MountainCar-v0.
    MountainCar {
        /// Position on the track (m).
        position: f64,
        /// Velocity (m per step).
        velocity: f64,
    },
    /// MountainCarContinuous-v0: MountainCar's hill, its flag at 0.45.
    MountainCarContinuous {
        /// Position on the track (m).
        position: f64,
        /// Velocity (m per step).
        velocity: f64,
    },
    /// Pendulum-v1.
    Pendulum {
        /// Angle (rad, 0 upright, unbounded).
        theta: f64,
        /// Angular velocity (rad/s).
        theta_dot: f64,
    },
}

impl Scene {
    /// The scene of `env`'s float64 `state` (its components in Gymnasium's order); `None` when
    /// the state has fewer components than the env's, or for an env a program registered or one
    /// whose actions are continuous (no picture here yet).
    pub fn of(env: envs::EnvKind, state: &[f64]) -> Option<Self> {
        Some(match env {
            envs::EnvKind::Registered(_) => return None,
            envs::EnvKind::Pendulum => Scene::Pendulum {
                theta: *state.first()?,
                theta_dot: *state.get(1)?,
            },
            envs::EnvKind::MountainCarContinuous => Scene::MountainCarContinuous {
                position: *state.first()?,
                velocity: *state.get(1)?,
            },
            envs::EnvKind::CartPole => Scene::CartPole {
                x: *state.first()?,
                theta: *state.get(2)?,
            },
            envs::EnvKind::Acrobot => Scene::Acrobot {
                theta1: *state.first()?,
                theta2: *state.get(1)?,
            },
            envs::EnvKind::MountainCar => Scene::MountainCar {
                position: *state.first()?,
                velocity: *state.get(1)?,
            },
        })
    }

    /// Hundredths of a second per frame: the nearest to Gymnasium's `render_fps`.
    fn delay(self) -> u16 {
        match self {
            Scene::CartPole { .. } => 2,
            Scene::Acrobot { .. } => 7,
            Scene::MountainCar { .. }
            | Scene::MountainCarContinuous { .. }
            | Scene::Pendulum { .. } => 3,
        }
    }

    /// Frames a second of its GIF (50, 14.3, 33.3).
    pub fn frames_per_second(self) -> f64 {
        100.0 / f64::from(self.delay())
    }

    /// What `action` does, for the caption.
    fn action_label(self, action: envs::Action) -> String {
        let a = match action {
            envs::Action::Discrete(a) => a,
            envs::Action::Continuous(values) => {
                let what = match self {
                    Scene::Pendulum { .. } => "torque",
                    _ => "force",
                };
                let values: Vec<String> = values.iter().map(|v| format!("{v:+.2}")).collect();
                return format!("{what} {}", values.join(" "));
            }
        };
        let label = match (self, a) {
            (Scene::CartPole { .. }, 0) => "push left",
            (Scene::CartPole { .. }, _) => "push right",
            (Scene::Acrobot { .. }, 0) => "torque -1",
            (Scene::Acrobot { .. }, 1) => "torque 0",
            (Scene::Acrobot { .. }, _) => "torque +1",
            (Scene::MountainCar { .. }, 0) => "push left",
            (Scene::MountainCar { .. }, 1) => "no push",
            (Scene::MountainCar { .. }, _) => "push right",
            // Their actions are continuous: above.
            (Scene::MountainCarContinuous { .. } | Scene::Pendulum { .. }, _) => "",
        };
        label.to_owned()
    }

    /// The state, for the caption's second line.
    fn describe(self) -> String {
        match self {
            Scene::CartPole { x, theta } => {
                format!("x {x:+.3} m  theta {:+.2} deg", theta.to_degrees())
            }
            Scene::Acrobot { theta1, theta2 } => format!(
                "theta1 {:+.1} deg  theta2 {:+.1} deg  tip {:+.2} m",
                theta1.to_degrees(),
                theta2.to_degrees(),
                -theta1.cos() - (theta1 + theta2).cos()
            ),
            Scene::MountainCar { position, velocity }
            | Scene::MountainCarContinuous { position, velocity } => {
                format!("position {position:+.3}  velocity {velocity:+.4}")
            }
            Scene::Pendulum { theta, theta_dot } => {
                // θ as Gymnasium's cost sees it, in [−180, 180).
                let normal = (theta + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                format!(
                    "theta {:+.1} deg from upright  speed {theta_dot:+.2} rad/s",
                    normal.to_degrees()
                )
            }
        }
    }
}

/// One frame: the state drawn and what the caption says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// The state drawn.
    pub scene: Scene,
    /// Steps taken before this frame (0 at the reset).
    pub step: u32,
    /// Return so far.
    pub total: f32,
    /// The action about to be taken, none on the last frame.
    pub action: Option<envs::Action>,
}

/// Width of a frame in pixels.
pub const WIDTH: u32 = 600;
/// Height of a frame in pixels.
pub const HEIGHT: u32 = 400;
/// Pixels per metre: the 4.8 m track across the frame.
const SCALE: f64 = WIDTH as f64 / 4.8;
/// The palette: every colour a frame holds, by index.
const PALETTE: [(u8, u8, u8); 8] = [
    (255, 255, 255), // background
    (0, 0, 0),       // track, cart, text
    (202, 152, 101), // pole (Gymnasium's)
    (129, 132, 203), // axle (Gymnasium's)
    (150, 150, 150), // the termination bounds, the caption's second line
    (200, 40, 40),   // the last frame's note when the episode terminated
    (0, 204, 204),   // Acrobot's links (Gymnasium's)
    (204, 204, 0),   // Acrobot's joints, MountainCar's flag (Gymnasium's)
];
const LINK: usize = 6;
const JOINT: usize = 7;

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

/// The path through `points` (pixels), back to the first when `closed`.
fn path_through(points: &[(f64, f64)], closed: bool) -> Option<tiny_skia::Path> {
    let mut pb = PathBuilder::new();
    for (k, &(x, y)) in points.iter().enumerate() {
        if k == 0 {
            pb.move_to(x as f32, y as f32);
        } else {
            pb.line_to(x as f32, y as f32);
        }
    }
    if closed {
        pb.close();
    }
    pb.finish()
}

/// Fills the polygon through `points` (pixels) with `paint`.
fn polygon(pixmap: &mut Pixmap, points: &[(f64, f64)], paint: &Paint) {
    if let Some(path) = path_through(points, true) {
        pixmap.fill_path(&path, paint, FillRule::Winding, Transform::identity(), None);
    }
}

/// Strokes the polyline through `points` (pixels), `width` wide with round ends, without
/// anti-aliasing.
fn polyline(pixmap: &mut Pixmap, points: &[(f64, f64)], width: f64, index: usize) {
    if let Some(path) = path_through(points, false) {
        let stroke = Stroke {
            width: width as f32,
            line_cap: LineCap::Round,
            ..Stroke::default()
        };
        pixmap.stroke_path(&path, &paint(index), &stroke, Transform::identity(), None);
    }
}

/// A disc of `radius` pixels at `(x, y)`, without anti-aliasing.
fn disc(pixmap: &mut Pixmap, (x, y): (f64, f64), radius: f64, index: usize) {
    if let Some(circle) = PathBuilder::from_circle(x as f32, y as f32, radius as f32) {
        pixmap.fill_path(
            &circle,
            &paint(index),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

/// Draws `frame` of an episode titled `title` (`terminated_at`: the steps of an episode that
/// terminated).
fn draw(frame: &Frame, title: &str, terminated_at: Option<u32>) -> anyhow::Result<Pixmap> {
    let mut pixmap = Pixmap::new(WIDTH, HEIGHT).ok_or_else(|| anyhow::anyhow!("no pixmap"))?;
    pixmap.fill(color(0));
    match frame.scene {
        Scene::CartPole { x, theta } => draw_cart_pole(&mut pixmap, x, theta),
        Scene::Acrobot { theta1, theta2 } => draw_acrobot(&mut pixmap, theta1, theta2),
        Scene::MountainCar { position, .. } => draw_mountain_car(&mut pixmap, position, 0.5),
        Scene::MountainCarContinuous { position, .. } => {
            draw_mountain_car(&mut pixmap, position, 0.45)
        }
        Scene::Pendulum { theta, .. } => draw_pendulum(&mut pixmap, theta),
    }
    let h = f64::from(HEIGHT);
    draw_text(&mut pixmap, title, 12.0, 22.0, 1.5, color(1));
    let action = frame.action.map_or_else(String::new, |a| {
        format!("  {}", frame.scene.action_label(a))
    });
    let caption = format!("step {:3}  return {:5.1}{action}", frame.step, frame.total);
    draw_text(&mut pixmap, &caption, 12.0, 46.0, 1.5, color(1));
    draw_text(
        &mut pixmap,
        &frame.scene.describe(),
        12.0,
        66.0,
        1.0,
        color(4),
    );
    if frame.action.is_none() {
        let (note, index) = match (terminated_at, frame.scene) {
            (Some(step), Scene::CartPole { .. }) => (format!("terminated after {step} steps"), 5),
            // Acrobot and MountainCar terminate by reaching their goal.
            (Some(step), _) => (format!("reached the goal after {step} steps"), 1),
            (None, _) => (format!("{} steps: the time limit", frame.step), 1),
        };
        draw_text(&mut pixmap, &note, 12.0, h - 40.0, 1.5, color(index));
    }
    Ok(pixmap)
}

/// Pixels per metre of the Acrobot scene: 2.2 m from the pivot to the frame's top and bottom.
const ACROBOT_SCALE: f64 = HEIGHT as f64 / 4.4;

/// The Acrobot scene: the pivot at the frame's centre, the line the tip must rise above, the
/// two links and their joints.
fn draw_acrobot(pixmap: &mut Pixmap, theta1: f64, theta2: f64) {
    let (w, h) = (f64::from(WIDTH), f64::from(HEIGHT));
    let pivot = (w / 2.0, h / 2.0);
    // Metres from the pivot (y up) to pixels (y down).
    let at = |x: f64, y: f64| (pivot.0 + x * ACROBOT_SCALE, pivot.1 - y * ACROBOT_SCALE);
    let goal = pivot.1 - ACROBOT_SCALE;
    rect(
        pixmap,
        pivot.0 - 2.2 * ACROBOT_SCALE,
        goal,
        4.4 * ACROBOT_SCALE,
        1.0,
        1,
    );
    let elbow = (theta1.sin(), -theta1.cos());
    let tip = (
        elbow.0 + (theta1 + theta2).sin(),
        elbow.1 - (theta1 + theta2).cos(),
    );
    let points = [at(0.0, 0.0), at(elbow.0, elbow.1), at(tip.0, tip.1)];
    polyline(pixmap, &points, 0.1 * ACROBOT_SCALE, LINK);
    for &p in &points[..2] {
        disc(pixmap, p, 0.1 * ACROBOT_SCALE / 1.5, JOINT);
    }
}

/// MountainCar's track: x in [−1.2, 0.6] across the frame.
const CAR_MIN_X: f64 = -1.2;
/// Pixels per unit of MountainCar's track.
const CAR_SCALE: f64 = WIDTH as f64 / 1.8;

/// The hill's height at `x`.
fn hill(x: f64) -> f64 {
    (3.0 * x).sin() * 0.45 + 0.55
}

/// The Pendulum scene: the rod from the pivot at the centre, θ = 0 straight up, θ growing
/// counter-clockwise as Gymnasium draws it.
fn draw_pendulum(pixmap: &mut Pixmap, theta: f64) {
    let (w, h) = (f64::from(WIDTH), f64::from(HEIGHT));
    let pivot = (w / 2.0, h / 2.0);
    let tip = (
        pivot.0 - theta.sin() * PENDULUM_SCALE,
        pivot.1 - theta.cos() * PENDULUM_SCALE,
    );
    polyline(pixmap, &[pivot, tip], 0.2 * PENDULUM_SCALE, LINK);
    disc(pixmap, pivot, 0.05 * PENDULUM_SCALE, JOINT);
}

/// Pixels per metre of the Pendulum scene: 2.2 m each way fit the frame's height.
const PENDULUM_SCALE: f64 = HEIGHT as f64 / 4.4;

/// The MountainCar scene: the hill, the flag at `goal` (0.5; 0.45 for the continuous one), the
/// car tilted with the slope.
fn draw_mountain_car(pixmap: &mut Pixmap, position: f64, goal: f64) {
    let h = f64::from(HEIGHT);
    // Track units to pixels, height 0 at the frame's bottom edge, as Gymnasium draws it.
    let at = |x: f64, y: f64| ((x - CAR_MIN_X) * CAR_SCALE, h - y * CAR_SCALE);
    let track: Vec<(f64, f64)> = (0..=100)
        .map(|k| {
            let x = CAR_MIN_X + 1.8 * f64::from(k) / 100.0;
            at(x, hill(x))
        })
        .collect();
    polyline(pixmap, &track, 2.0, 1);
    let (fx, fy) = at(goal, hill(goal));
    rect(pixmap, fx, fy - 50.0, 2.0, 50.0, 1);
    polygon(
        pixmap,
        &[
            (fx + 2.0, fy - 50.0),
            (fx + 2.0, fy - 40.0),
            (fx + 27.0, fy - 45.0),
        ],
        &paint(JOINT),
    );
    // The car: 40 × 20 px, 10 px above the track, turned by the slope's angle (Gymnasium's
    // `cos(3 x)`); `(along, up)` in pixels of the car's own frame, up away from the track.
    let (cx, cy) = at(position, hill(position));
    let (sin, cos) = (3.0 * position).cos().sin_cos();
    let turn = |along: f64, up: f64| (cx + along * cos - up * sin, cy - (along * sin + up * cos));
    let body = [
        turn(-20.0, 10.0),
        turn(20.0, 10.0),
        turn(20.0, 30.0),
        turn(-20.0, 30.0),
    ];
    polygon(pixmap, &body, &paint(1));
    for along in [-10.0, 10.0] {
        disc(pixmap, turn(along, 6.0), 5.0, 4);
    }
}

/// The CartPole scene.
fn draw_cart_pole(pixmap: &mut Pixmap, x: f64, theta: f64) {
    let (w, h) = (f64::from(WIDTH), f64::from(HEIGHT));
    // Gymnasium draws the cart's top at 100 px above the bottom (its y axis points up).
    let track_y = h - 100.0;
    rect(pixmap, 0.0, track_y, w, 1.0, 1);
    for bound in [-2.4, 2.4] {
        let bx = w / 2.0 + bound * SCALE;
        rect(pixmap, bx.clamp(0.0, w - 2.0), track_y - 60.0, 2.0, 70.0, 4);
    }
    let cart_x = w / 2.0 + x * SCALE;
    let (cart_w, cart_h) = (50.0, 30.0);
    rect(
        pixmap,
        cart_x - cart_w / 2.0,
        track_y - cart_h / 2.0,
        cart_w,
        cart_h,
        1,
    );
    // The pole: a 10 px wide, 125 px long bar from the axle, turned by theta.
    let axle_y = track_y - cart_h / 4.0;
    let (pole_w, pole_len) = (10.0, SCALE);
    let (sin, cos) = theta.sin_cos();
    let corners = [
        (-pole_w / 2.0, 0.0),
        (pole_w / 2.0, 0.0),
        (pole_w / 2.0, pole_len),
        (-pole_w / 2.0, pole_len),
    ];
    // Up the screen is -y; a positive angle leans the pole to the right.
    let pole = corners.map(|(px, py)| (cart_x + px * cos + py * sin, axle_y + px * sin - py * cos));
    polygon(pixmap, &pole, &smooth_paint(2));
    if let Some(circle) = PathBuilder::from_circle(cart_x as f32, axle_y as f32, 5.0) {
        pixmap.fill_path(
            &circle,
            &smooth_paint(3),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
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
            let delay = frames.first().map_or(2, |f| f.scene.delay());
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
                f.delay = if i + 1 == frames.len() { 100 } else { delay };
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
                scene: Scene::CartPole {
                    x: -0.5 + f64::from(step) * 0.1,
                    theta: 0.05 * f64::from(step),
                },
                step,
                total: step as f32,
                action: (step < n).then_some(envs::Action::Discrete((step % 2) as u8)),
            })
            .collect()
    }

    #[test]
    fn the_cart_and_pole_are_where_the_state_says() {
        let f = Frame {
            scene: Scene::CartPole { x: 1.0, theta: 0.0 },
            step: 0,
            total: 0.0,
            action: Some(envs::Action::Discrete(1)),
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
            scene: Scene::CartPole {
                x: 1.0,
                theta: 30f64.to_radians(),
            },
            ..f
        };
        let p = draw(&lean, "t", None).expect("draw");
        let tip = (425.0 + 120.0 * 0.5, 292.5 - 120.0 * 0.866);
        let px = p.pixel(tip.0 as u32, tip.1 as u32).expect("inside");
        assert_eq!((px.red(), px.green(), px.blue()), PALETTE[2]);
    }

    fn rgb(p: &Pixmap, x: f64, y: f64) -> (u8, u8, u8) {
        let px = p.pixel(x.round() as u32, y.round() as u32).expect("inside");
        (px.red(), px.green(), px.blue())
    }

    #[test]
    fn the_acrobot_links_are_where_the_state_says() {
        let frame = |theta1: f64, theta2: f64| Frame {
            scene: Scene::Acrobot { theta1, theta2 },
            step: 0,
            total: 0.0,
            action: Some(envs::Action::Discrete(2)),
        };
        let (cx, cy) = (f64::from(WIDTH) / 2.0, f64::from(HEIGHT) / 2.0);
        // Hanging straight down: both links below the pivot, nothing above it.
        let p = draw(&frame(0.0, 0.0), "t", None).expect("draw");
        assert_eq!(rgb(&p, cx, cy + 1.5 * ACROBOT_SCALE), PALETTE[LINK]);
        assert_eq!(rgb(&p, cx, cy - 0.5 * ACROBOT_SCALE), PALETTE[0]);
        // The elbow's joint, 1 m below the pivot.
        assert_eq!(rgb(&p, cx, cy + ACROBOT_SCALE), PALETTE[JOINT]);
        // The first link out to the right, the second folded up: the tip 1 m over the elbow.
        let p = draw(
            &frame(std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2),
            "t",
            None,
        )
        .expect("draw");
        assert_eq!(rgb(&p, cx + 0.5 * ACROBOT_SCALE, cy), PALETTE[LINK]);
        assert_eq!(
            rgb(&p, cx + ACROBOT_SCALE, cy - 0.6 * ACROBOT_SCALE),
            PALETTE[LINK]
        );
        assert_eq!(rgb(&p, cx, cy + 0.5 * ACROBOT_SCALE), PALETTE[0]);
        // The goal line, 1 m above the pivot.
        assert_eq!(
            rgb(&p, cx - 1.5 * ACROBOT_SCALE, cy - ACROBOT_SCALE),
            PALETTE[1]
        );
    }

    #[test]
    fn the_mountain_car_is_on_the_hill_where_the_state_says() {
        let frame = |position: f64| Frame {
            scene: Scene::MountainCar {
                position,
                velocity: 0.0,
            },
            step: 0,
            total: 0.0,
            action: Some(envs::Action::Discrete(1)),
        };
        let h = f64::from(HEIGHT);
        let at = |x: f64, y: f64| ((x - CAR_MIN_X) * CAR_SCALE, h - y * CAR_SCALE);
        for position in [-1.0, -0.6, 0.0, 0.3] {
            let p = draw(&frame(position), "t", None).expect("draw");
            let (x, y) = at(position, hill(position));
            // The body's middle: 20 px up from the track along the car's normal.
            let (sin, cos) = (3.0 * position).cos().sin_cos();
            assert_eq!(
                rgb(&p, x - 20.0 * sin, y - 20.0 * cos),
                PALETTE[1],
                "the car's body at {position}"
            );
            // The flag at 0.5.
            let (fx, fy) = at(0.5, hill(0.5));
            assert_eq!(rgb(&p, fx + 8.0, fy - 45.0), PALETTE[JOINT]);
        }
        // At the valley's bottom (x = -pi/6) the car sits level: nothing 35 px above it.
        let p = draw(&frame(-std::f64::consts::FRAC_PI_6), "t", None).expect("draw");
        let (x, y) = at(
            -std::f64::consts::FRAC_PI_6,
            hill(-std::f64::consts::FRAC_PI_6),
        );
        assert_eq!(rgb(&p, x, y - 35.0), PALETTE[0]);
    }

    #[test]
    fn a_state_becomes_its_envs_scene() {
        let state = [0.1, 0.2, 0.3, 0.4];
        assert_eq!(
            Scene::of(envs::EnvKind::CartPole, &state),
            Some(Scene::CartPole { x: 0.1, theta: 0.3 })
        );
        assert_eq!(
            Scene::of(envs::EnvKind::Acrobot, &state),
            Some(Scene::Acrobot {
                theta1: 0.1,
                theta2: 0.2
            })
        );
        assert_eq!(
            Scene::of(envs::EnvKind::MountainCar, &state[..2]),
            Some(Scene::MountainCar {
                position: 0.1,
                velocity: 0.2
            })
        );
        assert_eq!(Scene::of(envs::EnvKind::CartPole, &state[..2]), None);
        // Gymnasium's render rates: 50, 15 (14.3) and 30 (33.3) frames a second.
        let delays = [
            Scene::of(envs::EnvKind::CartPole, &state).map(Scene::delay),
            Scene::of(envs::EnvKind::Acrobot, &state).map(Scene::delay),
            Scene::of(envs::EnvKind::MountainCar, &state).map(Scene::delay),
        ];
        assert_eq!(delays, [Some(2), Some(7), Some(3)]);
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
