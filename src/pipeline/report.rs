//! Figures the build report derives from what a run measured: the time a
//! ShapeNet-size build would take at this run's rates ([`project`]), and the
//! CPU the stages used ([`cpu_use`], from the clocks read by [`StageCpu`]).
//!
//! The projection is arithmetic on this run's rates on this machine, not a
//! measurement: it assumes every model costs what this run's models cost on
//! average (ShapeNet meshes are heavier than the generated fixtures) and
//! leaves out discovery and finishing (shards and HNSW graphs).

use serde::{Deserialize, Serialize};

/// Models in ShapeNetCore v2 (55 categories).
pub const SHAPENET_CORE_V2_MODELS: u64 = 52_472;

/// What [`project`] says it is, in every report.
pub const PROJECTION_BASIS: &str =
    "projection of this run's measured rates on this machine onto ShapeNetCore v2 (52,472 models, 55 categories) at this run's viewpoints: not a measurement; assumes ShapeNet models cost what this run's did on average; leaves out discovery and finishing (shards, HNSW graphs)";

/// What one run measured, the input of [`project`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    /// Viewpoints per model.
    pub viewpoints: usize,
    /// Views rendered, embedded and written by this run.
    pub views: u64,
    /// Wall seconds of the stages (render → embed → write), overlapped.
    pub stages_s: f64,
    /// Busy seconds of each stage: loading and framing, rendering (both on
    /// the render thread), embedding, writing.
    pub load_and_frame_s: f64,
    pub render_s: f64,
    pub embed_s: f64,
    pub write_s: f64,
    /// The pre-pass of this run (every model loaded once for its box): the
    /// models it loaded and its wall seconds; `None` when it did not run (a
    /// resumed build).
    pub prepass: Option<(usize, f64)>,
}

/// A ShapeNet-size build at one run's rates (seconds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// What this is ([`PROJECTION_BASIS`]).
    pub basis: String,
    pub models: u64,
    pub viewpoints: usize,
    pub views: u64,
    /// The measured end-to-end rate it is projected at.
    pub views_per_s: f64,
    /// The stages at the measured end-to-end rate: the projected wall time.
    pub wall_s: f64,
    /// Each stage alone at its measured busy rate. Rendering and loading +
    /// framing share the render thread, so the pipeline can be no faster
    /// than `stage_bound_s`, the busiest thread.
    pub load_and_frame_only_s: f64,
    pub render_only_s: f64,
    pub embed_only_s: f64,
    pub write_only_s: f64,
    pub stage_bound_s: f64,
    /// The pre-pass (models loaded in parallel for their boxes) at this
    /// run's rate, when this run had one.
    pub prepass_s: Option<f64>,
    /// `wall_s` plus `prepass_s`.
    pub total_s: f64,
}

/// `m` projected onto a collection of `models` models with the same
/// viewpoints; `None` when the run embedded no view (nothing to scale).
pub fn project(m: &Measured, models: u64) -> Option<Projection> {
    if m.views == 0 || m.viewpoints == 0 || m.stages_s.is_nan() || m.stages_s <= 0.0 {
        return None;
    }
    let views = models * m.viewpoints as u64;
    let scale = views as f64 / m.views as f64;
    let wall_s = m.stages_s * scale;
    let (frame, render) = (m.load_and_frame_s * scale, m.render_s * scale);
    let (embed, write) = (m.embed_s * scale, m.write_s * scale);
    let prepass_s = m
        .prepass
        .filter(|&(n, s)| n > 0 && s > 0.0)
        .map(|(n, s)| s * models as f64 / n as f64);
    Some(Projection {
        basis: PROJECTION_BASIS.to_string(),
        models,
        viewpoints: m.viewpoints,
        views,
        views_per_s: m.views as f64 / m.stages_s,
        wall_s,
        load_and_frame_only_s: frame,
        render_only_s: render,
        embed_only_s: embed,
        write_only_s: write,
        stage_bound_s: (frame + render).max(embed).max(write),
        prepass_s,
        total_s: wall_s + prepass_s.unwrap_or(0.0),
    })
}

/// Seconds as the summary prints them: "42 s", "17.3 min", "4.2 h", "2.1 days".
pub fn human_duration(s: f64) -> String {
    if !s.is_finite() {
        return format!("{s} s");
    }
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else if s < 172_800.0 {
        format!("{:.1} h", s / 3600.0)
    } else {
        format!("{:.1} days", s / 86_400.0)
    }
}

/// `n` with thousands separators: 17000928 → "17,000,928".
fn thousands(n: u64) -> String {
    let d = n.to_string();
    let mut out = String::new();
    for (i, c) in d.chars().enumerate() {
        if i > 0 && (d.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// The projection in one line, as `build-index` and `bench --e2e` print it.
pub fn projection_line(p: &Projection) -> String {
    let prepass = p
        .prepass_s
        .map(|s| format!(", pre-pass {}", human_duration(s)))
        .unwrap_or_default();
    format!(
        "projected, not measured: ShapeNetCore v2 ({} models × {} viewpoints = {} views) at this run's {:.0} views/s on this machine: {} (render thread alone {}, embed alone {}{prepass})",
        thousands(p.models),
        p.viewpoints,
        thousands(p.views),
        p.views_per_s,
        human_duration(p.wall_s),
        human_duration(p.load_and_frame_only_s + p.render_only_s),
        human_duration(p.embed_only_s),
    )
}

/// CPU use in one line, as `build-index` prints it.
pub fn cpu_line(c: &CpuUse) -> String {
    format!(
        "CPU {:.1} s ({:.2} cores); stages {:.1} s ({:.2} cores): render {:.1} s ({:.2} cores), embed {:.1} s ({:.2} cores, {:.1} s of it on other threads: the backend's workers), write {:.1} s",
        c.process_s,
        c.process_cores,
        c.stages_s,
        c.stages_cores,
        c.render_s,
        c.render_cores,
        c.embed_s,
        c.embed_cores,
        c.other_threads_s,
        c.write_s
    )
}

/// CPU seconds this thread has used (`CLOCK_THREAD_CPUTIME_ID`; 0 where the
/// clock cannot be read).
pub fn thread_cpu_s() -> f64 {
    cpu_clock(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// CPU seconds this process has used, every thread (ended ones included)
/// together (`CLOCK_PROCESS_CPUTIME_ID`; 0 where the clock cannot be read).
pub fn process_cpu_s() -> f64 {
    cpu_clock(libc::CLOCK_PROCESS_CPUTIME_ID)
}

fn cpu_clock(clock: libc::clockid_t) -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec we own.
    if unsafe { libc::clock_gettime(clock, &mut ts) } != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// CPU seconds used so far by the threads of rayon's pool (the global one,
/// outside any pool): one reading per thread, summed. Blocks until every
/// thread of the pool has run it, so read it while the pool is idle.
pub fn pool_cpu_s() -> f64 {
    rayon::broadcast(|_| thread_cpu_s()).iter().sum()
}

/// Runs `f`, adding the CPU seconds this thread spent in it to `slot`.
pub fn on_thread_cpu<T>(slot: &mut f64, f: impl FnOnce() -> T) -> T {
    let t = thread_cpu_s();
    let out = f();
    *slot += thread_cpu_s() - t;
    out
}

/// The CPU clocks of one run of the stages: the process's and rayon's pool
/// at the start (and, after [`StageCpu::finish`], their use since), and what
/// each stage's thread used (filled by [`on_thread_cpu`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageCpu {
    /// The render thread: loading, framing, rasterising (and, with the CPU
    /// renderer, handing work to rayon's pool).
    pub render_thread_s: f64,
    /// rayon's global pool: the CPU renderer's workers.
    pub pool_s: f64,
    /// The embed thread: encoding, the inference backend's calling thread,
    /// silhouettes.
    pub embed_thread_s: f64,
    /// The writer (the caller's thread).
    pub write_thread_s: f64,
    /// The whole process over the stages.
    pub process_s: f64,
}

impl StageCpu {
    /// The clocks now, as the start of the stages.
    pub fn start() -> Self {
        StageCpu {
            pool_s: pool_cpu_s(),
            process_s: process_cpu_s(),
            ..StageCpu::default()
        }
    }

    /// Turns the start readings into the use since `start()`.
    pub fn finish(&mut self) {
        self.pool_s = pool_cpu_s() - self.pool_s;
        self.process_s = process_cpu_s() - self.process_s;
    }
}

/// What is counted where in [`CpuUse`], in every report.
pub const CPU_COUNTED: &str = "render: the render thread (load, frame, rasterise) and rayon's global pool (the CPU renderer's workers); embed: the embed thread (encoding, the inference call, silhouettes) plus every other thread of the process during the stages (other_threads_s: the inference backend's own workers, i.e. tract's pieces and pool or ONNX Runtime's intra-op threads, which cannot be told apart from outside; with the GPU renderer its driver threads land there too); write: the writer thread; process: every thread from the start of the build to its end";

/// CPU use of a build, in CPU seconds and cores (CPU seconds per wall second).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CpuUse {
    /// The whole build (network loading to finishing), every thread.
    pub process_s: f64,
    pub process_cores: f64,
    /// During the stages (render → embed → write), every thread.
    pub stages_s: f64,
    pub stages_cores: f64,
    pub render_s: f64,
    pub render_cores: f64,
    pub embed_s: f64,
    pub embed_cores: f64,
    /// The part of `embed_s` measured on the embed thread itself.
    pub embed_thread_s: f64,
    /// The part of `embed_s` that is every other thread's (see `counted`).
    pub other_threads_s: f64,
    pub write_s: f64,
    /// What each figure counts ([`CPU_COUNTED`]).
    pub counted: String,
}

/// The [`CpuUse`] of a build whose stages used `stages` over `stages_wall_s`
/// and whose process used `process_s` over `wall_s`.
pub fn cpu_use(stages: &StageCpu, process_s: f64, wall_s: f64, stages_wall_s: f64) -> CpuUse {
    let per = |cpu: f64, wall: f64| if wall > 0.0 { cpu / wall } else { 0.0 };
    let render_s = stages.render_thread_s + stages.pool_s;
    let measured = render_s + stages.embed_thread_s + stages.write_thread_s;
    let other_threads_s = (stages.process_s - measured).max(0.0);
    let embed_s = stages.embed_thread_s + other_threads_s;
    CpuUse {
        process_s,
        process_cores: per(process_s, wall_s),
        stages_s: stages.process_s,
        stages_cores: per(stages.process_s, stages_wall_s),
        render_s,
        render_cores: per(render_s, stages_wall_s),
        embed_s,
        embed_cores: per(embed_s, stages_wall_s),
        embed_thread_s: stages.embed_thread_s,
        other_threads_s,
        write_s: stages.write_thread_s,
        counted: CPU_COUNTED.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run() -> Measured {
        // 72 models × 324 views in 17 s, embedding the busiest stage.
        Measured {
            viewpoints: 324,
            views: 72 * 324,
            stages_s: 17.0,
            load_and_frame_s: 1.5,
            render_s: 3.0,
            embed_s: 16.0,
            write_s: 0.2,
            prepass: Some((72, 0.9)),
        }
    }

    #[test]
    fn projection_scales_every_measured_time_by_the_views() {
        let p = project(&run(), SHAPENET_CORE_V2_MODELS).unwrap();
        assert_eq!(p.views, 52_472 * 324);
        assert_eq!(p.views, 17_000_928);
        let scale = 52_472.0 / 72.0;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        assert!(close(p.wall_s, 17.0 * scale), "{}", p.wall_s);
        assert!(close(p.views_per_s, 72.0 * 324.0 / 17.0));
        // The projected wall is the views at the measured end-to-end rate.
        assert!(close(p.wall_s, p.views as f64 / p.views_per_s));
        assert!(close(p.render_only_s, 3.0 * scale));
        assert!(close(p.embed_only_s, 16.0 * scale));
        assert!(close(p.stage_bound_s, p.embed_only_s));
        assert!(close(p.prepass_s.unwrap(), 0.9 * scale));
        assert!(close(p.total_s, p.wall_s + p.prepass_s.unwrap()));
        assert!(p.basis.contains("projection") && p.basis.contains("52,472"));
        // A render-bound run: the render thread (framing + rendering) bounds it.
        let r = Measured {
            render_s: 20.0,
            ..run()
        };
        let p = project(&r, 1000).unwrap();
        assert!(close(p.stage_bound_s, (1.5 + 20.0) * 1000.0 / 72.0));
        assert_eq!(p.views, 324_000);
    }

    #[test]
    fn nothing_measured_projects_nothing_and_no_prepass_is_said() {
        assert_eq!(project(&Measured { views: 0, ..run() }, 10), None);
        assert_eq!(
            project(
                &Measured {
                    stages_s: 0.0,
                    ..run()
                },
                10
            ),
            None
        );
        let resumed = Measured {
            prepass: None,
            ..run()
        };
        let p = project(&resumed, 10).unwrap();
        assert_eq!(p.prepass_s, None);
        assert_eq!(p.total_s, p.wall_s);
    }

    #[test]
    fn cpu_use_attributes_the_unmeasured_threads_to_embedding() {
        let s = StageCpu {
            render_thread_s: 2.0,
            pool_s: 6.0,
            embed_thread_s: 10.0,
            write_thread_s: 0.5,
            process_s: 30.0,
        };
        let c = cpu_use(&s, 36.0, 20.0, 16.0);
        assert_eq!(c.render_s, 8.0);
        assert_eq!(c.other_threads_s, 11.5);
        assert_eq!(c.embed_s, 21.5);
        assert_eq!(c.write_s, 0.5);
        assert_eq!(c.process_cores, 1.8);
        assert_eq!(c.stages_cores, 30.0 / 16.0);
        assert_eq!(c.render_cores, 0.5);
        assert!(c.counted.contains("other_threads_s"));
        // Clock granularity can leave the process a hair under the parts:
        // never a negative remainder.
        let c = cpu_use(
            &StageCpu {
                process_s: 18.0,
                ..s
            },
            0.0,
            0.0,
            0.0,
        );
        assert_eq!(c.other_threads_s, 0.0);
        assert_eq!(c.embed_s, 10.0);
        assert_eq!((c.process_cores, c.stages_cores), (0.0, 0.0));
    }

    #[test]
    fn the_clocks_count_this_thread_s_work_and_the_pool_s() {
        let spin = |secs: f64| {
            let t = thread_cpu_s();
            let mut x = 0u64;
            while thread_cpu_s() - t < secs {
                x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(7));
            }
            x
        };
        let mut slot = 0.0;
        let p0 = process_cpu_s();
        on_thread_cpu(&mut slot, || spin(0.05));
        assert!(slot >= 0.05, "{slot}");
        assert!(process_cpu_s() - p0 >= 0.05);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        pool.install(|| {
            let before = pool_cpu_s();
            rayon::broadcast(|_| spin(0.02));
            assert!(pool_cpu_s() - before >= 0.04);
        });
    }

    #[test]
    fn the_summary_lines_say_projection_and_name_the_figures() {
        let p = project(&run(), SHAPENET_CORE_V2_MODELS).unwrap();
        let l = projection_line(&p);
        assert!(l.starts_with("projected, not measured: ShapeNetCore v2 (52,472 models × 324 viewpoints = 17,000,928 views) at this run's 1372 views/s"), "{l}");
        // 17 s × 52,472 / 72 = 12,389 s; embedding alone 16 s × 728.8.
        assert!(
            l.contains(
                ": 3.4 h (render thread alone 54.7 min, embed alone 3.2 h, pre-pass 10.9 min)"
            ),
            "{l}"
        );
        let c = cpu_use(
            &StageCpu {
                render_thread_s: 2.0,
                pool_s: 6.0,
                embed_thread_s: 10.0,
                write_thread_s: 0.5,
                process_s: 30.0,
            },
            36.0,
            20.0,
            16.0,
        );
        assert_eq!(
            cpu_line(&c),
            "CPU 36.0 s (1.80 cores); stages 30.0 s (1.88 cores): render 8.0 s (0.50 cores), embed 21.5 s (1.34 cores, 11.5 s of it on other threads: the backend's workers), write 0.5 s"
        );
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1000), "1,000");
    }

    #[test]
    fn durations_read_in_the_unit_that_fits() {
        assert_eq!(human_duration(42.4), "42 s");
        assert_eq!(human_duration(1038.0), "17.3 min");
        assert_eq!(human_duration(4.2 * 3600.0), "4.2 h");
        assert_eq!(human_duration(3.0 * 86_400.0), "3.0 days");
    }
}
