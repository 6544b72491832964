use super::*;
use crate::rl::replay::Batch;
use std::f32::consts::FRAC_PI_2;
use std::path::PathBuf;

fn empty_room() -> WorldConfig {
    let mut c = WorldConfig::default();
    c.walls.clear();
    c.obstacles.count = 0;
    c
}

fn buf(w: &NavWorld) -> Vec<f32> {
    vec![0.0; w.obs_dim()]
}

#[test]
fn kinematics_match_the_closed_form_arc() {
    // v = 1, ω = 1 for π/2 s: a quarter circle of radius 1 from (0, 0) heading +x.
    let p = integrate(Pose2::new(0.0, 0.0, 0.0), 1.0, 1.0, FRAC_PI_2);
    assert!((p.position.x - 1.0).abs() < 1e-6 && (p.position.y - 1.0).abs() < 1e-6);
    assert!((p.heading - FRAC_PI_2).abs() < 1e-6);
    // composed small steps land on the same arc
    let mut q = Pose2::new(0.0, 0.0, 0.0);
    for _ in 0..100 {
        q = integrate(q, 1.0, 1.0, FRAC_PI_2 / 100.0);
    }
    assert!((q.position - p.position).norm() < 1e-5);
    // straight line and turning on the spot
    let s = integrate(Pose2::new(1.0, 2.0, FRAC_PI_2), 0.5, 0.0, 0.1);
    assert!((s.position.x - 1.0).abs() < 1e-7 && (s.position.y - 2.05).abs() < 1e-6);
    let t = integrate(Pose2::new(1.0, 2.0, 0.0), 0.0, -1.0, 0.1);
    assert_eq!(t.position, Point2::new(1.0, 2.0));
    assert!((t.heading + 0.1).abs() < 1e-7);
}

#[test]
fn ray_cast_takes_the_nearest_of_several_shapes() {
    let mut w = NavWorld::new(empty_room()).unwrap();
    w.set_obstacles(&[
        Circle {
            center: Point2::new(4.0, 5.0),
            radius: 0.5,
        },
        Circle {
            center: Point2::new(6.0, 5.0),
            radius: 0.5,
        },
        Circle {
            center: Point2::new(2.0, 7.0),
            radius: 0.5,
        },
    ]);
    let o = Point2::new(2.0, 5.0);
    assert!((w.cast(o, Vector2::new(1.0, 0.0)) - 1.5).abs() < 1e-5);
    assert!((w.cast(o, Vector2::new(-1.0, 0.0)) - 2.0).abs() < 1e-5); // room wall x = 0
    assert!((w.cast(o, Vector2::new(0.0, 1.0)) - 1.5).abs() < 1e-5);
    assert!((w.cast(o, Vector2::new(0.0, -1.0)) - 5.0).abs() < 1e-5);
    // the observation sees the same, truncated to 3.5 m and normalised
    let mut obs = buf(&w);
    w.set_scene(Pose2::new(2.0, 5.0, 0.0), Point2::new(8.0, 8.0), &mut obs);
    assert!((obs[0] - 1.5 / 3.5).abs() < 1e-6); // ahead
    assert!((obs[6] - 1.5 / 3.5).abs() < 1e-6); // left (90°)
    assert!((obs[12] - 2.0 / 3.5).abs() < 1e-6); // behind
    assert_eq!(obs[18], 1.0); // right: 5 m, beyond range
}

#[test]
fn collision_at_contact() {
    let w = NavWorld::new(empty_room()).unwrap();
    // 0.2 m radius robot 0.2 m from the wall x = 0
    assert!(w.collides(Point2::new(0.2, 5.0)));
    assert!(!w.collides(Point2::new(0.201, 5.0)));
    let mut w = w;
    w.set_obstacles(&[Circle {
        center: Point2::new(5.0, 5.0),
        radius: 0.3,
    }]);
    assert!(w.collides(Point2::new(5.5, 5.0)));
    assert!(!w.collides(Point2::new(5.501, 5.0)));
}

#[test]
fn driving_into_a_wall_collides_and_is_terminal() {
    let mut w = NavWorld::new(empty_room()).unwrap();
    let mut obs = buf(&w);
    w.set_scene(Pose2::new(1.0, 5.0, PI), Point2::new(8.0, 5.0), &mut obs);
    let mut last = None;
    for _ in 0..20 {
        let s = w.step(&[1.0, 0.0], &mut obs);
        if s.done() {
            last = Some(s);
            break;
        }
    }
    let s = last.expect("robot should have hit the wall");
    assert_eq!(s.outcome, Outcome::Collision);
    assert!(s.terminated && !s.truncated);
    assert_eq!(s.reward, -100.0);
    assert_eq!(w.steps(), 8); // 0.8 m to contact at 0.1 m per step
}

#[test]
fn a_go_to_goal_law_reaches_the_goal_in_an_empty_room() {
    let mut w = NavWorld::new(empty_room()).unwrap();
    let mut obs = buf(&w);
    let spec = *w.obs_spec();
    for seed in 0..20 {
        w.reset(seed, &mut obs);
        let mut outcome = Outcome::Running;
        let mut total = 0.0;
        while outcome == Outcome::Running {
            let (c, s) = (obs[spec.beams + 1], obs[spec.beams + 2]);
            let bearing = s.atan2(c);
            let action = [2.0 * c.max(0.0) - 1.0, (2.0 * bearing).clamp(-1.0, 1.0)];
            let step = w.step(&action, &mut obs);
            total += step.reward;
            outcome = step.outcome;
        }
        assert_eq!(outcome, Outcome::Goal, "seed {seed}");
        assert!(total > 100.0, "seed {seed}: return {total}");
    }
}

#[test]
fn timeout_is_a_truncation() {
    let mut c = empty_room();
    c.episode.max_steps = 5;
    let mut w = NavWorld::new(c).unwrap();
    let mut obs = buf(&w);
    w.reset(3, &mut obs);
    for i in 1..=5 {
        let s = w.step(&[0.0, 0.0], &mut obs);
        assert_eq!(s.truncated, i == 5);
        assert!(!s.terminated);
    }
}

/// With `[sensor.memory]` the observation is the memoryless one with the traces of a
/// `History` that records every action against the goal of the observation it answered, as a
/// robot's controller does; a saved episode continues with its traces.
#[test]
fn a_world_with_memory_observes_the_traces_a_controller_keeps() {
    let plain_cfg = WorldConfig::default();
    let mut cfg = plain_cfg.clone();
    cfg.sensor.memory = Some(MemoryConfig::TRACES);
    let toml_text = toml::to_string(&cfg).unwrap();
    assert!(toml_text.contains("[sensor.memory]"), "{toml_text}");
    assert!(!toml::to_string(&plain_cfg).unwrap().contains("memory"));
    let (mut w, mut plain) = (
        NavWorld::new(cfg).unwrap(),
        NavWorld::new(plain_cfg).unwrap(),
    );
    let spec = *w.obs_spec();
    assert_eq!(spec.memory, itd3_core::Memory::TRACES);
    let (mut o, mut p) = (buf(&w), buf(&plain));
    assert_eq!((o.len(), p.len()), (32, 29));
    w.reset(5, &mut o);
    plain.reset(5, &mut p);
    assert_eq!(&o[29..], &[0.0; 3]);
    let mut h = History::NEW;
    let mut saved = None;
    let mut moved_closer = false;
    for k in 0..60 {
        // steer at the goal, with a wobble
        let g = w.pose().to_robot_frame(w.goal());
        let act = [0.6, 2.0 * g.y.atan2(g.x) + 0.2 * ((k % 3) as f32 - 1.0)];
        h.record(&spec, g, act);
        let (s, _) = (w.step(&act, &mut o), plain.step(&act, &mut p));
        assert_eq!(&o[..29], &p[..], "the traces only append");
        let want = h.trace_features(&spec, w.pose().to_robot_frame(w.goal()));
        assert_eq!(&o[29..], &want);
        moved_closer |= want[2] > 0.05;
        if k == 20 {
            saved = Some((w.save_episode(), o.clone()));
        }
        if s.done() {
            break;
        }
    }
    assert!(moved_closer, "the progress trace never rose");
    let (bytes, at_save) = saved.unwrap();
    let mut again = NavWorld::new(w.config().clone()).unwrap();
    let mut o2 = buf(&again);
    again.load_episode(&bytes, &mut o2).unwrap();
    assert_eq!(o2, at_save);
}

#[test]
fn same_seed_same_episode_bit_for_bit() {
    let mut c = WorldConfig::default();
    c.sensor.noise_std = 0.02;
    let (mut a, mut b) = (NavWorld::new(c.clone()).unwrap(), NavWorld::new(c).unwrap());
    let (mut oa, mut ob) = (buf(&a), buf(&b));
    a.reset(42, &mut oa);
    b.reset(7, &mut ob);
    b.reset(42, &mut ob);
    assert_eq!(a.obstacles(), b.obstacles());
    assert_eq!(a.obstacles().len(), 6);
    assert_eq!(oa, ob);
    for k in 0..50 {
        let act = [
            ((k * 7) % 11) as f32 / 11.0,
            ((k * 5) % 7) as f32 / 7.0 - 0.5,
        ];
        let (sa, sb) = (a.step(&act, &mut oa), b.step(&act, &mut ob));
        assert_eq!(sa, sb);
        assert_eq!(
            oa.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            ob.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        if sa.done() {
            break;
        }
    }
    let mut c = buf(&a);
    a.reset(43, &mut c);
    assert_ne!(a.obstacles(), b.obstacles());
}

#[test]
fn default_layouts_respect_clearances() {
    let mut w = NavWorld::default_world();
    let mut obs = buf(&w);
    for seed in 0..200 {
        w.reset(seed, &mut obs);
        let start = w.pose().position;
        assert!(
            w.clearance(start) > 0.2 + START_CLEARANCE - 1e-4,
            "seed {seed}"
        );
        assert!(w.clearance(w.goal()) > 0.2 + GOAL_CLEARANCE - 1e-4);
        assert!((w.goal() - start).norm() >= 1.5);
        assert!(obs.iter().all(|v| v.is_finite()));
    }
}

fn worlds_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("worlds")
}

#[test]
fn example_worlds_load_and_default_file_is_the_built_in_world() {
    let mut n = 0;
    for entry in std::fs::read_dir(worlds_dir()).unwrap() {
        let path = entry.unwrap().path();
        let cfg = WorldConfig::from_path(&path).unwrap_or_else(|e| panic!("{e}"));
        let mut w = NavWorld::new(cfg).unwrap();
        let mut obs = buf(&w);
        w.reset(1, &mut obs);
        n += 1;
    }
    assert!(n >= 3);
    let default = WorldConfig::from_path(&worlds_dir().join("default.toml")).unwrap();
    assert_eq!(default, WorldConfig::default());
    assert_eq!(
        NavWorld::default_world().obs_spec(),
        &itd3_core::ObsSpec::DEFAULT
    );
    // TOML round trip
    let back: WorldConfig = toml::from_str(&WorldConfig::default().to_toml()).unwrap();
    assert_eq!(back, WorldConfig::default());
}

/// A file with only a room and a wall is the built-in world's robot, sensor, episode limits
/// and reward in that room, with no random obstacles, starts and goals anywhere in it, and the
/// file's name; a section given in part keeps the defaults of the fields it leaves out.
#[test]
fn a_world_file_needs_only_its_room() {
    let dir = std::env::temp_dir().join(format!("itd3-world-minimal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let minimal = dir.join("my-lab.toml");
    let room = "[room]\nwidth = 8.0\nheight = 6.0\n[[walls]]\nfrom = [4.0, 0.0]\nto = [4.0, 4.5]\n";
    std::fs::write(&minimal, room).unwrap();
    let got = WorldConfig::from_path(&minimal).unwrap_or_else(|e| panic!("{e}"));
    let built_in = WorldConfig::default();
    let whole = Region {
        min: [0.5, 0.5],
        max: [7.5, 5.5],
    };
    let want = WorldConfig {
        name: "my-lab".into(),
        room: Room {
            width: 8.0,
            height: 6.0,
        },
        walls: vec![Segment::new([4.0, 0.0], [4.0, 4.5])],
        obstacles: ObstacleRule {
            count: 0,
            ..built_in.obstacles
        },
        start: whole,
        goal: whole,
        ..built_in.clone()
    };
    assert_eq!(got, want);
    assert_eq!(got.obs_spec(), itd3_core::ObsSpec::DEFAULT);
    let mut w = NavWorld::new(got).unwrap();
    let mut obs = buf(&w);
    w.reset(3, &mut obs);

    // Partly given sections; JSON reads the same way.
    let partial = dir.join("partial.json");
    let json = r#"{"name": "lab", "room": {"width": 8.0, "height": 6.0},
        "sensor": {"max_range": 12.0}, "obstacles": {"count": 3},
        "start": {"min": [1.0, 1.0], "max": [2.0, 2.0]}}"#;
    std::fs::write(&partial, json).unwrap();
    let got = WorldConfig::from_path(&partial).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(got.name, "lab");
    assert_eq!(
        got.sensor,
        SensorConfig {
            max_range: 12.0,
            ..built_in.sensor
        }
    );
    assert_eq!(
        got.obstacles,
        ObstacleRule {
            count: 3,
            ..built_in.obstacles
        }
    );
    assert_eq!(got.start.max, [2.0, 2.0]);
    assert_eq!(got.goal, whole);

    // Defaults are still checked, and unknown fields still refused.
    let tiny = dir.join("tiny.toml");
    std::fs::write(&tiny, "[room]\nwidth = 0.3\nheight = 6.0\n").unwrap();
    let e = WorldConfig::from_path(&tiny).unwrap_err().to_string();
    assert!(e.contains("`start`") && e.contains("no free space"), "{e}");
    let typo = dir.join("typo.toml");
    std::fs::write(&typo, format!("{room}[sensor]\nmax_rang = 5.0\n")).unwrap();
    let e = WorldConfig::from_path(&typo).unwrap_err().to_string();
    assert!(e.contains("max_rang"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
fn err_of(edit: impl FnOnce(&mut WorldConfig)) -> String {
    let mut c = WorldConfig::default();
    edit(&mut c);
    c.validate()
        .expect_err("edit should make the world invalid")
        .to_string()
}

#[test]
fn every_world_file_error_names_the_field() {
    let cases: Vec<(String, &str)> = vec![
        (err_of(|c| c.room.width = -1.0), "room.width"),
        (err_of(|c| c.room.height = f32::NAN), "room.height"),
        (
            err_of(|c| c.walls.push(Segment::new([1.0, 1.0], [11.0, 1.0]))),
            "walls[2].to",
        ),
        (err_of(|c| c.wall_end_radius = -0.01), "wall_end_radius"),
        (err_of(|c| c.wall_end_radius = 0.3), "wall_end_radius"),
        (
            err_of(|c| {
                c.fixed_obstacles.push(Circle {
                    center: Point2::new(9.9, 5.0),
                    radius: 0.5,
                })
            }),
            "fixed_obstacles[0]",
        ),
        (
            err_of(|c| {
                c.fixed_obstacles.push(Circle {
                    center: Point2::new(5.0, 5.0),
                    radius: -0.5,
                })
            }),
            "fixed_obstacles[0].radius",
        ),
        (
            err_of(|c| c.obstacles.radius_min = -0.1),
            "obstacles.radius_min",
        ),
        (
            err_of(|c| c.obstacles.radius_max = 0.1),
            "obstacles.radius_max",
        ),
        (
            err_of(|c| c.obstacles.radius_max = 6.0),
            "obstacles.radius_max",
        ),
        (err_of(|c| c.obstacles.count = 1000), "obstacles.count"),
        (
            err_of(|c| c.obstacles.clearance = -1.0),
            "obstacles.clearance",
        ),
        (err_of(|c| c.robot.radius = 0.0), "robot.radius"),
        (err_of(|c| c.robot.dt = 0.0), "robot.dt"),
        (
            err_of(|c| c.robot.max_linear = f32::INFINITY),
            "robot.max_linear",
        ),
        (err_of(|c| c.robot.max_angular = -1.0), "robot.max_angular"),
        (err_of(|c| c.robot.min_linear = 2.0), "robot.min_linear"),
        (err_of(|c| c.sensor.beams = 0), "sensor.beams"),
        (err_of(|c| c.sensor.max_range = 0.0), "sensor.max_range"),
        (err_of(|c| c.sensor.noise_std = -0.1), "sensor.noise_std"),
        (
            err_of(|c| c.sensor.goal_distance_scale = 0.0),
            "sensor.goal_distance_scale",
        ),
        (
            err_of(|c| {
                c.sensor.memory = Some(MemoryConfig {
                    decay: 1.0,
                    progress_scale: 2.5,
                })
            }),
            "sensor.memory.decay",
        ),
        (
            err_of(|c| {
                c.sensor.memory = Some(MemoryConfig {
                    decay: 0.98,
                    progress_scale: f32::NAN,
                })
            }),
            "sensor.memory.progress_scale",
        ),
        (err_of(|c| c.episode.max_steps = 0), "episode.max_steps"),
        (
            err_of(|c| c.episode.goal_tolerance = 0.0),
            "episode.goal_tolerance",
        ),
        (
            err_of(|c| c.episode.min_goal_distance = -1.0),
            "episode.min_goal_distance",
        ),
        (err_of(|c| c.reward.goal = f32::NAN), "reward.goal"),
        (
            err_of(|c| c.reward.clearance_band = -0.5),
            "reward.clearance_band",
        ),
        (
            err_of(|c| c.reward.clearance_cost = f32::INFINITY),
            "reward.clearance_cost",
        ),
        (err_of(|c| c.start.min = [9.8, 5.0]), "start.min"),
        (err_of(|c| c.goal.max = [12.0, 9.0]), "goal"),
        (
            err_of(|c| {
                c.goal = Region {
                    min: [0.0, 0.0],
                    max: [0.1, 0.1],
                };
            }),
            "goal",
        ),
    ];
    for (msg, field) in cases {
        assert!(
            msg.contains(&format!("`{field}`")),
            "{msg} should name {field}"
        );
    }
    let no_space = err_of(|c| {
        c.goal = Region {
            min: [0.0, 0.0],
            max: [0.1, 0.1],
        }
    });
    assert!(no_space.contains("no free space"), "{no_space}");
    let outside = err_of(|c| {
        c.fixed_obstacles.push(Circle {
            center: Point2::new(9.9, 5.0),
            radius: 0.5,
        })
    });
    assert!(outside.contains("outside the room"), "{outside}");
}

#[test]
fn parse_errors_name_the_file_and_field() {
    let dir = std::env::temp_dir().join(format!("itd3-world-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let typo = dir.join("typo.toml");
    std::fs::write(
        &typo,
        WorldConfig::default()
            .to_toml()
            .replace("radius_min", "radius_mni"),
    )
    .unwrap();
    let e = WorldConfig::from_path(&typo).unwrap_err().to_string();
    assert!(e.contains("typo.toml") && e.contains("radius_mni"), "{e}");
    let json = dir.join("bad.json");
    std::fs::write(&json, r#"{"name": 3}"#).unwrap();
    let e = WorldConfig::from_path(&json).unwrap_err().to_string();
    assert!(e.contains("bad.json") && e.contains("invalid type"), "{e}");
    let e = WorldConfig::from_path(&dir.join("missing.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cannot read") && e.contains("missing.toml"),
        "{e}"
    );
    let bad_value = dir.join("neg.toml");
    std::fs::write(
        &bad_value,
        WorldConfig::default()
            .to_toml()
            .replace("radius = 0.2", "radius = -0.2"),
    )
    .unwrap();
    let e = WorldConfig::from_path(&bad_value).unwrap_err().to_string();
    assert!(e.contains("`robot.radius`"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_thin_post_between_two_bin_centres_shows_in_the_binned_scan() {
    // A 3 cm post 2 m away at bearing 5°: between the centres of bin 0 (0°) and bin 1 (15°),
    // inside bin 0's sector [-7.5°, 7.5°). Everything else is beyond the 3.5 m range.
    let post = Circle {
        center: Point2::new(
            5.0 + 2.0 * 5f32.to_radians().cos(),
            5.0 + 2.0 * 5f32.to_radians().sin(),
        ),
        radius: 0.03,
    };
    let pose = Pose2::new(5.0, 5.0, 0.0);
    let goal = Point2::new(9.0, 9.0);
    // The dense LiDAR (the default, 360 rays): ray 5 passes through the post's centre, so
    // bin 0 holds 2 − 0.03 m; every other bin sees nothing in range.
    let mut w = NavWorld::new(empty_room()).unwrap();
    assert_eq!(w.ranges().len(), 360);
    w.set_obstacles(&[post]);
    let mut obs = buf(&w);
    w.set_scene(pose, goal, &mut obs);
    assert!((obs[0] - 1.97 / 3.5).abs() < 1e-5, "bin 0 reads {}", obs[0]);
    assert!(obs[1..24].iter().all(|&b| b == 1.0), "{:?}", &obs[..24]);
    // The robot's own binning of the same returns gives the same bins.
    let mut bins = [0.0; 24];
    w.obs_spec().bin_scan(&w.scan(), &mut bins).unwrap();
    assert_eq!(&bins[..], &obs[..24]);
    // One ray per bin centre (`rays = beams`, the old sensor) misses the post entirely.
    let mut sparse = empty_room();
    sparse.sensor.rays = 24;
    let mut w = NavWorld::new(sparse).unwrap();
    w.set_obstacles(&[post]);
    w.set_scene(pose, goal, &mut obs);
    assert_eq!(obs[0], 1.0);
}

/// A ray along a zero-thickness wall's line never meets its end; with `wall_end_radius` a post
/// at each end of every internal wall shows in the scan, stops the robot, and is put at the
/// walls of generated rooms too.
#[test]
fn wall_end_posts_show_end_on_and_are_hit() {
    // the default world's wall y = 3.3 runs from x = 2 to 6; the robot looks along its line
    let pose = Pose2::new(0.5, 3.3, 0.0);
    let goal = Point2::new(9.0, 9.0);
    let world = |radius: f32| {
        let mut c = WorldConfig::default();
        c.obstacles.count = 0;
        c.wall_end_radius = radius;
        NavWorld::new(c).unwrap()
    };
    let mut obs = buf(&world(0.0));
    let mut bare = world(0.0);
    bare.set_scene(pose, goal, &mut obs);
    assert_eq!(obs[0], 1.0, "the wall's end is invisible end-on");
    let mut capped = world(0.05);
    capped.set_scene(pose, goal, &mut obs);
    assert!((obs[0] - 1.45 / 3.5).abs() < 1e-5, "bin 0 reads {}", obs[0]);
    // two posts for each of the two internal walls, none for the room's own
    assert_eq!(capped.obstacles().len(), 4);
    // passing 22 cm from the wall's line clears a bare end (the body's radius is 20 cm) and
    // hits a 5 cm post
    let past_the_end = |mut w: NavWorld| {
        let mut obs = buf(&w);
        w.set_scene(Pose2::new(0.5, 3.52, 0.0), goal, &mut obs);
        (0..30).find_map(|_| {
            let out = w.step(&[1.0, 0.0], &mut obs);
            out.done().then_some(out.outcome)
        })
    };
    assert_eq!(past_the_end(world(0.0)), None);
    assert_eq!(past_the_end(world(0.05)), Some(Outcome::Collision));
    // generated rooms get them too
    let c = WorldConfig {
        wall_end_radius: 0.05,
        ..WorldConfig::generated()
    };
    let mut w = NavWorld::new(c).unwrap();
    for seed in 0..20 {
        w.reset(seed, &mut obs);
        let internal = &w.walls()[4..];
        for end in internal.iter().flat_map(|s| [s.from, s.to]) {
            assert!(
                w.obstacles()
                    .iter()
                    .any(|o| o.center == end && o.radius == 0.05),
                "seed {seed}: no post at ({}, {})",
                end.x,
                end.y
            );
        }
    }
}

#[test]
fn dropout_returns_read_as_invalid_and_the_rest_are_kept() {
    let mut c = empty_room();
    c.sensor.dropout = 0.3;
    let mut w = NavWorld::new(c).unwrap();
    let mut obs = buf(&w);
    w.reset(11, &mut obs);
    let dropped = w.ranges().iter().filter(|r| r.is_nan()).count();
    assert!((60..160).contains(&dropped), "{dropped} of 360 dropped");
    assert!(obs.iter().all(|v| v.is_finite()));
    // a sensor config outside [0, 1) is refused by name
    let mut bad = empty_room();
    bad.sensor.dropout = 1.0;
    let err = NavWorld::new(bad).unwrap_err().to_string();
    assert!(err.contains("sensor.dropout"), "{err}");
    let mut bad = empty_room();
    bad.sensor.rays = 12;
    let err = NavWorld::new(bad).unwrap_err().to_string();
    assert!(err.contains("sensor.rays"), "{err}");
}

#[test]
fn every_generated_episode_has_a_reachable_goal_in_free_space() {
    let mut w = NavWorld::new(WorldConfig::generated()).unwrap();
    let mut obs = buf(&w);
    let body = w.config().robot.radius;
    let mut rooms = std::collections::HashSet::new();
    for seed in 0..150 {
        w.reset(seed, &mut obs);
        let (start, goal) = (w.pose().position, w.goal());
        assert!(w.clearance(start) > body, "seed {seed}: start in contact");
        assert!(w.clearance(goal) > body, "seed {seed}: goal in contact");
        let grid = ReachGrid::flood(&w.room(), w.walls(), w.obstacles(), body + 0.06, start);
        assert!(grid.reaches(goal), "seed {seed}: goal walled off");
        assert!((goal - start).norm() >= w.config().episode.min_goal_distance);
        rooms.insert(w.room().width.to_bits());
    }
    assert!(rooms.len() > 100, "every episode draws its own room");
}

#[test]
fn a_share_of_generated_rooms_mixes_with_the_files_own() {
    let c = WorldConfig {
        generator: Some(GeneratorConfig {
            share: 0.5,
            ..GeneratorConfig::default()
        }),
        ..WorldConfig::default()
    };
    let mut w = NavWorld::new(c).unwrap();
    let mut obs = buf(&w);
    let own = (0..200)
        .filter(|&seed| {
            w.reset(seed, &mut obs);
            w.room() == WorldConfig::default().room && w.walls().len() == 6
        })
        .count();
    assert!(
        (70..130).contains(&own),
        "{own} of 200 episodes in the file's room"
    );
}

/// The detour curriculum: with `detour_share = 1` nearly every episode's free path is at least
/// `min_detour` times its straight line, in the file's room and in generated ones; at 0 every
/// episode is the one the world without the field draws, and few are detours.
#[test]
fn a_detour_share_draws_goals_the_way_round() {
    let world = |share: f32, detour_share: f32| {
        NavWorld::new(WorldConfig {
            generator: Some(GeneratorConfig {
                share,
                detour_share,
                ..GeneratorConfig::default()
            }),
            ..WorldConfig::default()
        })
        .unwrap()
    };
    let detours = |w: &mut NavWorld| {
        let mut obs = buf(w);
        (0..100u64)
            .filter(|&seed| {
                w.reset(seed, &mut obs);
                let straight = (w.goal() - w.pose().position).norm();
                w.free_path_distance()
                    .is_some_and(|free| free >= 1.25 * straight)
            })
            .count()
    };
    for share in [0.0, 1.0] {
        let (plain, curriculum) = (
            detours(&mut world(share, 0.0)),
            detours(&mut world(share, 1.0)),
        );
        assert!(plain < 40, "share {share}: {plain} detours in 100 without");
        assert!(
            curriculum >= 75,
            "share {share}: {curriculum} detours in 100 with"
        );
    }
    // off, the episodes are those drawn before the curriculum existed, bit for bit: start
    // and goal of the first seeds, as 723222c's code (without the field) drew them
    let before: [[u32; 4]; 4] = [
        [1087736407, 1072890394, 1088398580, 1090539483],
        [1074626946, 1073237011, 1086417050, 1083066771],
        [1083574788, 1065759504, 1088476472, 1093248053],
        [1092026728, 1076867810, 1057497408, 1090319538],
    ];
    let mut off = world(0.5, 0.0);
    let mut obs = buf(&off);
    for (seed, want) in (0u64..).zip(before) {
        off.reset(seed, &mut obs);
        let (p, g) = (off.pose().position, off.goal());
        assert_eq!([p.x, p.y, g.x, g.y].map(f32::to_bits), want, "seed {seed}");
    }
    let bad = GeneratorConfig {
        detour_share: 1.5,
        ..GeneratorConfig::default()
    };
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("detour_share"));
    let bad = GeneratorConfig {
        min_detour: 0.5,
        ..GeneratorConfig::default()
    };
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("min_detour"));
}

/// The next-door curriculum: with `neighbour_share = 1` every episode in a room of dead-end
/// offices starts in one office with its goal in the office next door, most of them the way
/// round; every other room draws the episode it drew without the field, bit for bit.
#[test]
fn a_neighbour_share_starts_next_door_to_the_goal() {
    let world = |neighbour_share: f32| {
        NavWorld::new(WorldConfig {
            generator: Some(GeneratorConfig {
                share: 1.0,
                dead_end_offices: true,
                neighbour_share,
                ..GeneratorConfig::default()
            }),
            ..WorldConfig::default()
        })
        .unwrap()
    };
    let (mut plain, mut next_door) = (world(0.0), world(1.0));
    let mut obs = buf(&plain);
    let inside = |r: &Region, p: Point2<f32>| {
        (r.min[0]..=r.max[0]).contains(&p.x) && (r.min[1]..=r.max[1]).contains(&p.y)
    };
    let episode = |w: &NavWorld| {
        let (p, g) = (w.pose(), w.goal());
        [p.position.x, p.position.y, p.heading, g.x, g.y].map(f32::to_bits)
    };
    let (mut offices, mut around) = (0, 0);
    for seed in 0..200u64 {
        plain.reset(seed, &mut obs);
        next_door.reset(seed, &mut obs);
        let pairs = &next_door.layout.neighbours;
        assert_eq!(
            pairs.is_empty(),
            plain.layout.neighbours.is_empty(),
            "seed {seed}: the same room"
        );
        if pairs.is_empty() {
            assert_eq!(episode(&plain), episode(&next_door), "seed {seed}");
            continue;
        }
        offices += 1;
        let (s, g) = (next_door.pose().position, next_door.goal());
        assert!(
            pairs
                .iter()
                .any(|[a, b]| inside(a, s) && inside(b, g) || inside(b, s) && inside(a, g)),
            "seed {seed}: start {s:?} and goal {g:?} not in offices side by side"
        );
        let straight = (g - s).norm();
        if next_door
            .free_path_distance()
            .is_some_and(|free| free >= 1.3 * straight)
        {
            around += 1;
        }
    }
    assert!(offices >= 20, "{offices} rooms of dead-end offices in 200");
    assert!(
        2 * around >= offices,
        "{around} of {offices} next-door episodes the way round"
    );
    let bad = GeneratorConfig {
        neighbour_share: -0.1,
        ..GeneratorConfig::default()
    };
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("neighbour_share"));
}

/// With a goal behind a wall, the straight-line progress reward pays most for driving at the
/// wall; the geodesic one pays most for driving toward the doorway.
#[test]
fn geodesic_progress_pays_for_the_way_round_a_wall() {
    let mut c = empty_room();
    // a wall across the room at x = 5, with a doorway at its top (y from 8.5 to 10)
    c.walls.push(Segment::new([5.0, 0.0], [5.0, 8.5]));
    let (start, goal) = (Pose2::new(3.0, 3.0, 0.0), Point2::new(7.0, 3.0));
    let drive = |metric: ProgressMetric, heading: f32| {
        let mut c = c.clone();
        c.reward.progress_metric = metric;
        c.reward.proximity = 0.0;
        let mut w = NavWorld::new(c).unwrap();
        let mut obs = buf(&w);
        let p = start.position;
        w.set_scene(Pose2::new(p.x, p.y, heading), goal, &mut obs);
        (0..5)
            .map(|_| w.step(&[1.0, 0.0], &mut obs).reward)
            .sum::<f32>()
    };
    let (at_wall, toward_door) = (0.0, FRAC_PI_2);
    let straight = [at_wall, toward_door].map(|h| drive(ProgressMetric::Straight, h));
    let geodesic = [at_wall, toward_door].map(|h| drive(ProgressMetric::Geodesic, h));
    // 0.5 m of driving: 12.5 of progress at most, less 0.5 of step costs
    assert!(straight[0] > 11.0 && straight[1] < 0.0, "{straight:?}");
    assert!(
        geodesic[1] > 11.0 && geodesic[1] > geodesic[0] + 5.0,
        "{geodesic:?}"
    );
}

/// The privileged tail: behind a wall, the free-path direction points to the doorway while the
/// observation's straight-line bearing points at the wall; the robot's own features are the
/// same with the tail as without it.
#[test]
fn the_privileged_tail_points_round_the_wall_and_leaves_the_observation_alone() {
    let mut c = empty_room();
    // a wall across the room at x = 5, with a doorway at its top (y from 8.5 to 10)
    c.walls.push(Segment::new([5.0, 0.0], [5.0, 8.5]));
    c.reward.progress_metric = ProgressMetric::Geodesic;
    let (pose, goal) = (Pose2::new(3.0, 3.0, 0.0), Point2::new(7.0, 3.0));
    let mut plain = NavWorld::new(c.clone()).unwrap();
    let mut with = NavWorld::new(c).unwrap().with_privileged(true);
    let (mut a, mut b) = (buf(&plain), buf(&with));
    assert_eq!(b.len(), a.len() + PRIVILEGED_DIM);
    plain.set_scene(pose, goal, &mut a);
    with.set_scene(pose, goal, &mut b);
    let n = a.len();
    assert_eq!(a[..], b[..n]);
    // straight ahead (east) is the goal's bearing: cos 1, sin 0
    assert!(
        (a[n - 4] - 1.0).abs() < 1e-6 && a[n - 3].abs() < 1e-6,
        "{a:?}"
    );
    let [distance, cos, sin] = [b[n], b[n + 1], b[n + 2]];
    // the way round: up to the doorway (about 5.9 m), then down to the goal (about 6.2 m)
    let scale = with.obs_spec().goal_distance_scale;
    assert!((10.0..13.5).contains(&(distance * scale)), "{distance}");
    // toward the doorway at (5, 9.25): up and to the right, mostly up
    assert!(sin > 0.85 && cos > 0.0 && cos < 0.5, "cos {cos}, sin {sin}");
    assert!((cos * cos + sin * sin - 1.0).abs() < 1e-4);
    // turned to face north, the same direction is straight ahead, a little to the right
    with.set_scene(Pose2::new(3.0, 3.0, FRAC_PI_2), goal, &mut b);
    assert!(b[n + 1] > 0.85 && b[n + 2] < 0.0, "{:?}", &b[n..]);
}

/// With a clearance cost the progress reward measures the wide path: past a doorway it is
/// longer than the plain free path, and a robot at the doorway's edge is farther from the goal
/// by it than one in the doorway's middle.
#[test]
fn a_clearance_cost_makes_the_doorways_edge_farther_than_its_middle() {
    let mut c = empty_room();
    // a wall across the room at x = 5 with a 1.5 m doorway from y = 4.25 to 5.75
    c.walls.push(Segment::new([5.0, 0.0], [5.0, 4.25]));
    c.walls.push(Segment::new([5.0, 5.75], [5.0, 10.0]));
    c.reward.progress_metric = ProgressMetric::Geodesic;
    let goal = Point2::new(8.0, 5.0);
    let distance_from = |c: &WorldConfig, p: Point2<f32>| {
        let mut w = NavWorld::new(c.clone()).unwrap();
        let mut obs = buf(&w);
        w.set_scene(Pose2::new(p.x, p.y, 0.0), goal, &mut obs);
        w.progress_distance().unwrap()
    };
    let (middle, edge) = (Point2::new(4.5, 5.0), Point2::new(4.5, 4.55));
    let plain = [middle, edge].map(|p| distance_from(&c, p));
    c.reward.clearance_band = 0.5;
    c.reward.clearance_cost = 2.0;
    let wide = [middle, edge].map(|p| distance_from(&c, p));
    assert!(
        wide[0] > plain[0] && wide[1] > plain[1],
        "{wide:?} vs {plain:?}"
    );
    // the plain path barely minds the 0.45 m offset; the costed one pays for it
    assert!((plain[1] - plain[0]).abs() < 0.1, "{plain:?}");
    assert!(wide[1] - wide[0] > 0.2, "{wide:?}");
}

/// A scene and its reflection in the line y = 5 (a wall, a post, the robot's pose and goal, and
/// the turns of three steps): the mirror of every observation, privileged tail and traces
/// included, is the mirrored scene's, and so is every reward.
#[test]
fn the_mirror_of_a_transition_is_the_transition_in_the_mirrored_room() {
    let reflect = |p: Point2<f32>| Point2::new(p.x, 10.0 - p.y);
    let room = |flip: bool| {
        let mut c = empty_room();
        let f = |p: Point2<f32>| if flip { reflect(p) } else { p };
        c.walls = vec![Segment {
            from: f(Point2::new(2.0, 3.0)),
            to: f(Point2::new(6.0, 3.5)),
        }];
        c.sensor.memory = Some(config::MemoryConfig::TRACES);
        c.reward.progress_metric = ProgressMetric::Straight;
        let mut w = NavWorld::new(c).unwrap().with_privileged(true);
        let mut obs = buf(&w);
        let heading = if flip { -0.3 } else { 0.3 };
        w.set_scene(
            Pose2::new(5.0, 5.0, heading),
            f(Point2::new(8.0, 2.0)),
            &mut obs,
        );
        w.set_obstacles(&[Circle {
            center: f(Point2::new(6.0, 4.2)),
            radius: 0.3,
        }]);
        w
    };
    let (mut a, mut b) = (room(false), room(true));
    let mirror = a.mirror().expect("the world has a mirror");
    assert_eq!(mirror.obs.len(), a.obs_dim());
    let (mut oa, mut ob) = (buf(&a), buf(&b));
    let mut batch = Batch::new(2, a.obs_dim(), 2);
    for turn in [0.4, -0.7, 0.9] {
        let (sa, sb) = (
            a.step(&[0.2, turn], &mut oa),
            b.step(&[0.2, -turn], &mut ob),
        );
        assert!(
            (sa.reward - sb.reward).abs() < 1e-5,
            "{} {}",
            sa.reward,
            sb.reward
        );
        assert_eq!(sa.outcome, sb.outcome);
        // row 0 stays, row 1 is mirrored
        for (j, v) in oa.iter().enumerate() {
            batch.obs[j * 2] = *v;
            batch.obs[j * 2 + 1] = *v;
        }
        batch.act[2..].copy_from_slice(&[turn, turn]);
        batch.mirror_rows(1..2, &mirror);
        for (j, (v, w)) in oa.iter().zip(&ob).enumerate() {
            assert_eq!(batch.obs[j * 2], *v);
            assert!(
                (batch.obs[j * 2 + 1] - w).abs() < 1e-4,
                "feature {j}: {} against {w}",
                batch.obs[j * 2 + 1]
            );
        }
        assert_eq!(batch.act[3], -turn);
    }
}
