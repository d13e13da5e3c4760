//! PNG rendering without a plotting stack: an RGB canvas with rectangles, lines and a
//! 5×7 bitmap font, the final-map figure and spike rasters (like the paper's figures).
mod font;

pub type Rgb = [u8; 3];

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("png encoding: {0}")]
    Png(#[from] png::EncodingError),
    #[error("{0}")]
    Input(String),
}

pub const WHITE: Rgb = [255, 255, 255];
pub const BLACK: Rgb = [0, 0, 0];
pub const GREY: Rgb = [200, 200, 200];

/// Colours of the 8 cell states (close to the paper's map figure).
pub const STATE_COLOURS: [Rgb; 8] = [
    [255, 255, 255], // unexplored
    [250, 246, 170], // start
    [200, 236, 190], // goal
    [150, 224, 246], // step
    [198, 216, 250], // crossroad
    [206, 180, 250], // free
    [250, 172, 146], // obstacle
    [138, 136, 130], // dead end
];

pub struct Canvas {
    pub width: u32,
    pub height: u32,
    pub px: Vec<Rgb>,
}

impl Canvas {
    pub fn new(width: u32, height: u32, bg: Rgb) -> Canvas {
        Canvas {
            width,
            height,
            px: vec![bg; (width * height) as usize],
        }
    }
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            self.px[(y as u32 * self.width + x as u32) as usize] = c;
        }
    }
    pub fn get(&self, x: u32, y: u32) -> Rgb {
        self.px[(y * self.width + x) as usize]
    }
    pub fn rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
        for yy in y.max(0)..(y + h).min(self.height as i64) {
            for xx in x.max(0)..(x + w).min(self.width as i64) {
                self.px[(yy as u32 * self.width + xx as u32) as usize] = c;
            }
        }
    }
    pub fn outline(&mut self, x: i64, y: i64, w: i64, h: i64, t: i64, c: Rgb) {
        self.rect(x, y, w, t, c);
        self.rect(x, y + h - t, w, t, c);
        self.rect(x, y, t, h, c);
        self.rect(x + w - t, y, t, h, c);
    }
    /// Thick line (square brush of side `t`).
    pub fn line(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, t: i64, c: Rgb) {
        let n = (x1 - x0).abs().max((y1 - y0).abs()).max(1);
        for i in 0..=n {
            let x = x0 + (x1 - x0) * i / n;
            let y = y0 + (y1 - y0) * i / n;
            self.rect(x - t / 2, y - t / 2, t, t, c);
        }
    }
    pub fn disc(&mut self, cx: i64, cy: i64, r: i64, c: Rgb) {
        for y in -r..=r {
            for x in -r..=r {
                if x * x + y * y <= r * r {
                    self.set(cx + x, cy + y, c);
                }
            }
        }
    }
    /// Text at (x, y) top-left, glyphs scaled by `s`; returns the width drawn.
    pub fn text(&mut self, x: i64, y: i64, s: i64, text: &str, c: Rgb) -> i64 {
        let mut cx = x;
        for ch in text.chars() {
            let g = font::glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits >> (4 - col) & 1 == 1 {
                        self.rect(cx + col * s, y + row as i64 * s, s, s, c);
                    }
                }
            }
            cx += 6 * s;
        }
        cx - x
    }
    pub fn text_width(text: &str, s: i64) -> i64 {
        text.chars().count() as i64 * 6 * s
    }
    /// Vertical text (rotated 90° counter-clockwise), bottom at y.
    pub fn text_up(&mut self, x: i64, y: i64, s: i64, text: &str, c: Rgb) {
        let mut cy = y;
        for ch in text.chars() {
            let g = font::glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits >> (4 - col) & 1 == 1 {
                        self.rect(x + row as i64 * s, cy - col * s - s, s, s, c);
                    }
                }
            }
            cy -= 6 * s;
        }
    }

    pub fn encode_png(&self) -> Result<Vec<u8>, VizError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            // The pixels are RGB already: no copy of a multi-MB image.
            w.write_image_data(self.px.as_flattened())?;
        }
        Ok(out)
    }
}

/// Final map figure: cells coloured by state (row 0 = y 0 at the top), position numbers
/// and state ids on small grids, the robot path as a line, start (circle) and goal
/// (square) marked, and a legend.
pub fn map_png(
    map: &[u8],
    width: u32,
    height: u32,
    path: &[u32],
    start: u32,
    goal: u32,
    title: &str,
) -> Result<Vec<u8>, VizError> {
    if map.len() != (width * height) as usize {
        return Err(VizError::Input(format!(
            "map has {} cells, expected {width}×{height}",
            map.len()
        )));
    }
    let side = width.max(height) as i64;
    let cell = (720 / side).clamp(2, 90);
    let (mx, my) = (50i64, 50i64);
    let gw = cell * width as i64;
    let gh = cell * height as i64;
    let legend_w = 260;
    let mut c = Canvas::new(
        (mx + gw + 40 + legend_w) as u32,
        (my + gh + 40).max(360) as u32,
        WHITE,
    );
    c.text(mx, 16, 3, title, BLACK);
    let centre = |p: u32| {
        let (x, y) = ((p - 1) % width, (p - 1) / width);
        (
            mx + x as i64 * cell + cell / 2,
            my + y as i64 * cell + cell / 2,
        )
    };
    for y in 0..height {
        for x in 0..width {
            let k = map[(y * width + x) as usize].min(7) as usize;
            let (px, py) = (mx + x as i64 * cell, my + y as i64 * cell);
            c.rect(px, py, cell, cell, STATE_COLOURS[k]);
            if cell >= 8 {
                c.outline(px, py, cell + 1, cell + 1, 1, BLACK);
            }
            if cell >= 40 {
                let p = y * width + x + 1;
                c.text(px + 3, py + 3, 1, &p.to_string(), BLACK);
                let s = (cell / 30).max(1);
                c.text(
                    px + cell - 7 * s,
                    py + cell - 9 * s,
                    s,
                    &k.to_string(),
                    BLACK,
                );
            }
        }
    }
    c.outline(mx, my, gw + 1, gh + 1, 1, BLACK);
    if cell >= 24 {
        for x in 0..width {
            c.text(
                mx + x as i64 * cell + cell / 2 - 3,
                my + gh + 8,
                1,
                &x.to_string(),
                BLACK,
            );
        }
        for y in 0..height {
            c.text(
                mx - 20,
                my + y as i64 * cell + cell / 2 - 3,
                1,
                &y.to_string(),
                BLACK,
            );
        }
    }
    let t = (cell / 12).clamp(1, 5);
    let path_col = [200, 30, 30];
    for w in path.windows(2) {
        let (a, b) = (centre(w[0]), centre(w[1]));
        c.line(a.0, a.1, b.0, b.1, t, path_col);
    }
    let r = (cell / 5).max(1);
    for &p in path {
        let (x, y) = centre(p);
        c.disc(x, y, (r / 2).max(1), path_col);
    }
    let (sx, sy) = centre(start);
    c.disc(sx, sy, r + 1, [30, 120, 30]);
    let (gx, gy) = centre(goal);
    c.outline(
        gx - r - 2,
        gy - r - 2,
        2 * r + 5,
        2 * r + 5,
        t.max(2),
        [30, 30, 180],
    );
    // legend
    let lx = mx + gw + 40;
    let mut ly = my;
    for k in (0..8).rev() {
        c.rect(lx, ly, 24, 24, STATE_COLOURS[k]);
        c.outline(lx, ly, 24, 24, 1, BLACK);
        c.text(
            lx + 32,
            ly + 6,
            2,
            &format!("({k}) {}", vocab::CellState::label_of(k as u8)),
            BLACK,
        );
        ly += 30;
    }
    ly += 8;
    c.line(lx, ly + 10, lx + 24, ly + 10, 3, path_col);
    c.text(lx + 32, ly + 4, 2, "robot path", BLACK);
    ly += 30;
    c.disc(lx + 12, ly + 10, 8, [30, 120, 30]);
    c.text(lx + 32, ly + 4, 2, "start", BLACK);
    ly += 30;
    c.outline(lx + 2, ly + 1, 20, 20, 3, [30, 30, 180]);
    c.text(lx + 32, ly + 4, 2, "goal", BLACK);
    c.encode_png()
}

/// A raster row group: label prefix, rows and marker colour.
pub struct RasterRow {
    pub label: String,
    pub colour: Rgb,
}

/// Spike raster: `rows` bottom to top (like the paper: MemCue0 at the bottom, PPC3 at
/// the top), `spikes` as (tick, row); ticks `t0..=t1`. When the window is short every
/// spike tick gets a faint guide line and a tick label, so operations are visible.
pub fn raster_png(
    rows: &[RasterRow],
    spikes: &[(u64, u32)],
    t0: u64,
    t1: u64,
    title: &str,
) -> Result<Vec<u8>, VizError> {
    if rows.is_empty() || t1 < t0 {
        return Err(VizError::Input("raster needs rows and t1 ≥ t0".into()));
    }
    let label_w = rows
        .iter()
        .map(|r| Canvas::text_width(&r.label, 2))
        .max()
        .unwrap_or(0)
        + 20;
    let plot_w: i64 = 1400;
    let row_h: i64 = (600 / rows.len() as i64).clamp(6, 40);
    let plot_h = row_h * rows.len() as i64;
    let (mx, my) = (label_w + 10, 50i64);
    let short = t1 - t0 <= 1500;
    let bottom = if short { 110 } else { 60 };
    let mut c = Canvas::new(
        (mx + plot_w + 30) as u32,
        (my + plot_h + bottom) as u32,
        WHITE,
    );
    c.text(mx, 16, 3, title, BLACK);
    let span = (t1 - t0).max(1) as i64;
    let xof = |t: u64| mx + ((t - t0) as i64 * (plot_w - 1)) / span;
    let yof = |r: u32| my + plot_h - (r as i64 + 1) * row_h + row_h / 2;
    for (i, r) in rows.iter().enumerate() {
        let y = yof(i as u32);
        c.rect(mx, y, plot_w, 1, [235, 235, 235]);
        if row_h >= 10 {
            c.text(
                mx - 12 - Canvas::text_width(&r.label, 2),
                y - 7,
                2,
                &r.label,
                BLACK,
            );
        } else if row_h >= 6 {
            c.text(
                mx - 8 - Canvas::text_width(&r.label, 1),
                y - 3,
                1,
                &r.label,
                BLACK,
            );
        }
    }
    let inside: Vec<&(u64, u32)> = spikes
        .iter()
        .filter(|(t, r)| *t >= t0 && *t <= t1 && (*r as usize) < rows.len())
        .collect();
    if short {
        let mut ticks: Vec<u64> = inside.iter().map(|s| s.0).collect();
        ticks.sort();
        ticks.dedup();
        let mut last_label: Option<i64> = None;
        for &t in &ticks {
            let x = xof(t);
            c.rect(x, my, 1, plot_h, [225, 225, 225]);
            if last_label.is_none_or(|l| x - l >= 18) {
                c.text_up(x - 6, my + plot_h + 8 + 6 * 2 * 6, 2, &t.to_string(), BLACK);
                last_label = Some(x);
            }
        }
    }
    if !short {
        // A labelled x axis: round ticks every `step` ms.
        let step = nice_step(t1 - t0, 10);
        let mut t = t0.div_ceil(step) * step;
        while t <= t1 {
            let x = xof(t);
            c.rect(x, my + plot_h, 1, 6, BLACK);
            let label = t.to_string();
            c.text(
                x - Canvas::text_width(&label, 2) / 2,
                my + plot_h + 10,
                2,
                &label,
                BLACK,
            );
            t += step;
        }
    }
    let m = (row_h / 4).clamp(1, 5);
    for &&(t, r) in &inside {
        let (x, y) = (xof(t), yof(r));
        c.rect(x - m / 2, y - m, m.max(2), 2 * m, rows[r as usize].colour);
    }
    c.outline(mx, my, plot_w, plot_h, 1, BLACK);
    let axis = format!("simulation time (ms) {t0} - {t1}");
    c.text(
        mx + plot_w / 2 - Canvas::text_width(&axis, 2) / 2,
        my + plot_h + bottom - 24,
        2,
        &axis,
        BLACK,
    );
    c.encode_png()
}

/// Everything the figures of one run are drawn from. `hipponav run` and the
/// map-store (behind `hipponav launch`) both fill this and call [`run_figures`],
/// so the same run gives the same PNG bytes whichever way it was run.
/// (tick, neuron) pairs of one population.
pub type TickSpikes<'a> = &'a [(u64, u32)];

pub struct RunPicture<'a> {
    pub name: &'a str,
    pub width: u32,
    pub height: u32,
    pub final_map: &'a [u8],
    /// Every cell the robot stood on, in order, backtracking included (1-based
    /// positions; consecutive repeats are ignored).
    pub trajectory: &'a [u32],
    pub start: u32,
    pub goal: u32,
    pub goal_reached: bool,
    pub iterations: u64,
    /// Bits of the memory cue (MemCue rows of the raster).
    pub cue_bits: u32,
    /// Output-layer spikes (tick, neuron: cue bits then 8 contents) and PPC
    /// spikes (tick, 0..4); None: no rasters.
    pub spikes: Option<(TickSpikes<'a>, TickSpikes<'a>)>,
    /// Last tick of the run (raster x axis).
    pub end_tick: u64,
    /// Start tick of the first iteration's neighbour recall, for
    /// spike_raster_iter1.png (None: not drawn).
    pub iter1_window: Option<u64>,
}

/// The outcome as a figure title says it.
pub fn outcome_title(name: &str, goal_reached: bool, iterations: u64) -> String {
    if goal_reached {
        format!("{name} - goal reached in {iterations} iterations")
    } else {
        format!("{name} - goal unachievable ({iterations} iterations)")
    }
}

/// final_map.png (map, full trajectory, outcome in the title), and with spikes
/// spike_raster.png (whole run) and spike_raster_iter1.png (first recall window).
pub fn run_figures(p: &RunPicture) -> Result<Vec<(&'static str, Vec<u8>)>, VizError> {
    let mut traj: Vec<u32> = Vec::with_capacity(p.trajectory.len());
    for &c in p.trajectory {
        if traj.last() != Some(&c) {
            traj.push(c);
        }
    }
    let title = outcome_title(p.name, p.goal_reached, p.iterations);
    let map = || {
        map_png(
            p.final_map,
            p.width,
            p.height,
            &traj,
            p.start,
            p.goal,
            &title,
        )
    };
    let Some((ol, ppc)) = p.spikes else {
        return Ok(vec![("final_map.png", map()?)]);
    };
    let b = p.cue_bits;
    let mut rows = Vec::new();
    for i in 0..b {
        rows.push(RasterRow {
            label: format!("MemCue{i}"),
            colour: [20, 20, 230],
        });
    }
    for k in 0..8 {
        rows.push(RasterRow {
            label: format!("MemCont{k}"),
            colour: [230, 20, 20],
        });
    }
    for k in 0..4 {
        rows.push(RasterRow {
            label: format!("PPC{k}"),
            colour: [20, 150, 20],
        });
    }
    let pts: Vec<(u64, u32)> = ol
        .iter()
        .copied()
        .chain(ppc.iter().map(|&(t, n)| (t, b + 8 + n)))
        .collect();
    let end = p.end_tick.max(1);
    // The figures are independent and each is ms of drawing and encoding at the
    // end of a run (the map-store's Done waits for them): draw them side by side.
    let (rows, pts) = (&rows, &pts);
    let (map, raster, iter1) = std::thread::scope(|s| {
        let map = s.spawn(map);
        let iter1 = p
            .iter1_window
            .map(|t0| s.spawn(move || raster_png(rows, pts, t0, t0 + 120, "Iter. 1 - check map")));
        let raster = raster_png(rows, pts, 0, end, &format!("{} - output spikes", p.name));
        let join = |h: std::thread::ScopedJoinHandle<'_, Result<Vec<u8>, VizError>>| {
            h.join()
                .unwrap_or_else(|_| Err(VizError::Input("figure thread panicked".into())))
        };
        (join(map), raster, iter1.map(join))
    });
    let mut files = vec![("final_map.png", map?), ("spike_raster.png", raster?)];
    if let Some(f) = iter1 {
        files.push(("spike_raster_iter1.png", f?));
    }
    Ok(files)
}

/// Colours of the series of a [`scatter_png`] (one per planner), in order.
pub const SERIES_COLOURS: [Rgb; 6] = [
    [30, 90, 200],
    [220, 90, 20],
    [30, 150, 60],
    [170, 40, 160],
    [120, 120, 120],
    [200, 30, 30],
];

/// One series of a scatter plot: its name (legend) and its points.
pub struct Series<'a> {
    pub name: &'a str,
    pub points: &'a [(f64, f64)],
}

/// A scatter plot of points per series, one colour each (legend at the top right),
/// axes from 0 to the largest value, and the diagonal y = x drawn grey when
/// `diagonal` (e.g. path length against the shortest path: every point on or above it).
pub fn scatter_png(
    series: &[Series],
    title: &str,
    x_label: &str,
    y_label: &str,
    diagonal: bool,
) -> Result<Vec<u8>, VizError> {
    if series.len() > SERIES_COLOURS.len() {
        return Err(VizError::Input(format!(
            "{} series, at most {} colours",
            series.len(),
            SERIES_COLOURS.len()
        )));
    }
    let pts = series.iter().flat_map(|s| s.points.iter());
    if let Some(p) = pts.clone().find(|p| !p.0.is_finite() || !p.1.is_finite()) {
        return Err(VizError::Input(format!("point {p:?} is not finite")));
    }
    let max = pts.fold(1.0f64, |m, p| m.max(p.0).max(p.1)).max(1.0);
    let step = nice_step(max.ceil() as u64, 8).max(1);
    let top = ((max / step as f64).ceil() as u64).max(1) * step;
    let (mx, my, side) = (80i64, 60i64, 560i64);
    let mut c = Canvas::new((mx + side + 40) as u32, (my + side + 70) as u32, WHITE);
    c.text(mx, 20, 2, title, BLACK);
    let px = |x: f64| mx + (x / top as f64 * side as f64).round() as i64;
    let py = |y: f64| my + side - (y / top as f64 * side as f64).round() as i64;
    let mut t = 0;
    while t <= top {
        let (x, y) = (px(t as f64), py(t as f64));
        c.line(x, my + side, x, my + side + 5, 1, BLACK);
        c.line(mx - 5, y, mx, y, 1, BLACK);
        if t > 0 {
            c.line(x, my, x, my + side, 1, [235, 235, 235]);
            c.line(mx, y, mx + side, y, 1, [235, 235, 235]);
        }
        let l = t.to_string();
        c.text(
            x - Canvas::text_width(&l, 1) / 2,
            my + side + 10,
            1,
            &l,
            BLACK,
        );
        c.text(mx - 10 - Canvas::text_width(&l, 1), y - 3, 1, &l, BLACK);
        t += step;
    }
    c.outline(mx, my, side + 1, side + 1, 1, BLACK);
    if diagonal {
        c.line(px(0.0), py(0.0), px(top as f64), py(top as f64), 1, GREY);
    }
    c.text(
        mx + side / 2 - Canvas::text_width(x_label, 2) / 2,
        my + side + 30,
        2,
        x_label,
        BLACK,
    );
    c.text_up(
        14,
        my + side / 2 + Canvas::text_width(y_label, 2) / 2,
        2,
        y_label,
        BLACK,
    );
    for (i, s) in series.iter().enumerate() {
        let col = SERIES_COLOURS[i];
        for &(x, y) in s.points {
            c.disc(px(x), py(y), 4, col);
        }
        let ly = my + 10 + 22 * i as i64;
        c.disc(mx + 18, ly + 7, 5, col);
        c.text(
            mx + 30,
            ly,
            2,
            &format!("{} ({})", s.name, s.points.len()),
            col,
        );
    }
    c.encode_png()
}

/// A round step for about `n` axis ticks over `span` (1, 2 or 5 times a power of 10).
pub fn nice_step(span: u64, n: u64) -> u64 {
    let raw = (span / n.max(1)).max(1);
    let mut p = 1u64;
    while p * 10 <= raw {
        p *= 10;
    }
    [1, 2, 5, 10]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10 * p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(png_bytes: &[u8]) -> (u32, u32, Vec<u8>) {
        let dec = png::Decoder::new(png_bytes);
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    #[test]
    fn map_png_colours_cells() {
        let map = [0, 5, 4, 5, 5, 4, 4, 5, 5, 4, 6, 0, 2, 3, 5, 0];
        let bytes = map_png(&map, 4, 4, &[3, 7, 6], 3, 13, "test").unwrap();
        let (w, h, px) = decode(&bytes);
        assert!(w > 300 && h > 300);
        // a pixel near the top-right corner of cell (2,2) (obstacle) has its colour
        let cell = 90i64;
        let (x, y) = (50 + 2 * cell + cell - 6, 50 + 2 * cell + 14);
        let i = ((y as u32 * w + x as u32) * 3) as usize;
        assert_eq!(&px[i..i + 3], &STATE_COLOURS[6]);
        assert!(map_png(&map, 3, 3, &[], 1, 2, "x").is_err());
    }

    #[test]
    fn nice_steps() {
        assert_eq!(nice_step(8100, 10), 1000);
        assert_eq!(nice_step(300, 10), 50);
        assert_eq!(nice_step(0, 10), 1);
    }

    #[test]
    fn figures_drop_repeated_cells_and_title_the_outcome() {
        let map = [1, 3, 3, 2];
        let pic = |traj: &'static [u32]| RunPicture {
            name: "w",
            width: 2,
            height: 2,
            final_map: &map,
            trajectory: traj,
            start: 1,
            goal: 4,
            goal_reached: true,
            iterations: 2,
            cue_bits: 3,
            spikes: Some((&[(5, 1)], &[(6, 0)])),
            end_tick: 100,
            iter1_window: None,
        };
        let a = run_figures(&pic(&[1, 2, 2, 4])).unwrap();
        let b = run_figures(&pic(&[1, 2, 4])).unwrap();
        assert_eq!(a[0].1, b[0].1);
        let names: Vec<&str> = a.iter().map(|f| f.0).collect();
        assert_eq!(names, ["final_map.png", "spike_raster.png"]);
        assert_eq!(
            outcome_title("w", false, 7),
            "w - goal unachievable (7 iterations)"
        );
    }

    #[test]
    fn scatter_draws_each_series_in_its_colour() {
        let a = [(10.0, 12.0), (20.0, 20.0)];
        let b = [(5.0, 30.0)];
        let bytes = scatter_png(
            &[
                Series {
                    name: "paper",
                    points: &a,
                },
                Series {
                    name: "wavefront",
                    points: &b,
                },
            ],
            "t",
            "shortest",
            "path",
            true,
        )
        .unwrap();
        let (_, _, px) = decode(&bytes);
        for col in &SERIES_COLOURS[..2] {
            assert!(px.chunks(3).any(|p| p == col));
        }
        assert!(!px.chunks(3).any(|p| p == SERIES_COLOURS[2]));
        let e = scatter_png(
            &[Series {
                name: "x",
                points: &[(f64::NAN, 1.0)],
            }],
            "t",
            "x",
            "y",
            false,
        );
        assert!(e.is_err());
    }

    #[test]
    fn raster_draws_markers() {
        let rows: Vec<RasterRow> = (0..4)
            .map(|i| RasterRow {
                label: format!("N{i}"),
                colour: [0, 0, 255],
            })
            .collect();
        let bytes = raster_png(&rows, &[(10, 0), (20, 3)], 0, 100, "r").unwrap();
        let (_, _, px) = decode(&bytes);
        assert!(px.chunks(3).any(|p| p == [0, 0, 255]));
    }
}
