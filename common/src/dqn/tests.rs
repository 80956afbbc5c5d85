use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{Device, Tensor, Var};
use proptest::prelude::*;

use super::qnet::{QConfig, QNet, argmax};
use super::replay::{ReplayBuffer, Sampled};
use super::state::{
    ActionSpace, CompactState, Q_IN_CHANNELS, TOP_K, q_input_sparse, state_len, top_k_channels,
    write_q_input,
};
use super::train::{DqnConfig, DqnTrainer, dqn_loss};
use crate::ipc::actor_to_learner::{FLAG_DONE, FLAG_TERMINAL, TransitionHeader};
use crate::labels::{Category, NUM_CHANNELS, UNKNOWN_CHANNEL};
use crate::nets::{ConvBackend, Preset};
use crate::runfile::Variant;

const CELLS: usize = 32;
const N: usize = CELLS * CELLS;

fn qcfg(variant: Variant) -> QConfig {
    QConfig {
        preset: Preset::Default,
        variant,
        cells: CELLS,
        backend: ConvBackend::Fast,
    }
}

fn dcfg() -> DqnConfig {
    DqnConfig {
        gamma: 0.9,
        learning_rate: 1e-3,
        target_update: 1000,
    }
}

/// A completion where cell i's top class is i % 41 with p = 0.7, then (i+1) % 41 with 0.2.
fn completion() -> (Vec<f32>, Vec<f32>) {
    let mut p = vec![0.1 / 39.0; NUM_CHANNELS * N];
    for i in 0..N {
        p[(i % 41) * N + i] = 0.7;
        p[((i + 1) % 41) * N + i] = 0.2;
    }
    let c: Vec<f32> = (0..N).map(|i| (i % 5) as f32 / 4.0).collect();
    (p, c)
}

fn observed() -> Vec<u8> {
    (0..N)
        .map(|i| if i % 3 == 0 { 7 } else { UNKNOWN_CHANNEL as u8 })
        .collect()
}

fn state(seed: u8) -> CompactState {
    let (mut p, c) = completion();
    p[usize::from(seed % 41) * N] = 0.99;
    CompactState::build(
        Variant::Sscnav,
        Category::Bed,
        CELLS,
        &observed(),
        Some((&p, &c)),
    )
    .unwrap()
}

#[test]
fn the_compact_state_keeps_the_top_classes_and_expands_per_variant() {
    let (p, c) = completion();
    let obs = observed();
    let goal = Category::Toilet;
    let mut x = vec![0f32; Q_IN_CHANNELS * N];
    let at = |x: &[f32], ch: usize, i: usize| x[ch * N + i];
    for variant in [Variant::Sscnav, Variant::F, Variant::Bc, Variant::Sa] {
        let s = CompactState::build(variant, goal, CELLS, &obs, Some((&p, &c))).unwrap();
        assert_eq!(s.bytes().len(), state_len(CELLS, TOP_K));
        s.write_q_input(&mut x).unwrap();
        for i in [0usize, 1, 100, 1023] {
            assert!(
                (at(&x, i % 41, i) - 0.7).abs() < 0.003,
                "{variant:?} cell {i}"
            );
            assert!((at(&x, (i + 1) % 41, i) - 0.2).abs() < 0.003);
            let want_conf = match variant {
                Variant::F => 1.0,
                Variant::Bc => f32::from(i % 3 == 0),
                _ => (i % 5) as f32 / 4.0,
            };
            assert!((at(&x, 41, i) - want_conf).abs() < 0.003, "{variant:?}");
            assert_eq!(at(&x, 42 + goal.channel(), i), 1.0);
            assert_eq!(at(&x, 42, i), 0.0);
            // The target map: the completion's target channel.
            assert_eq!(at(&x, 86, i), at(&x, goal.channel(), i));
        }
        // Mass kept: the top two (0.9) plus two of the 0.1/39 tails.
        let kept: f32 = (0..41).map(|ch| at(&x, ch, 5)).sum();
        assert!((kept - (0.9 + 2.0 * 0.1 / 39.0)).abs() < 0.01, "{kept}");
    }
    let s = CompactState::build(Variant::Cf, goal, CELLS, &obs, None).unwrap();
    s.write_q_input(&mut x).unwrap();
    assert_eq!(at(&x, 7, 0), 1.0);
    assert_eq!(at(&x, UNKNOWN_CHANNEL, 1), 1.0);
    assert_eq!(at(&x, 7, 1), 0.0);
    assert_eq!(at(&x, 41, 0), 0.0);
    assert_eq!((0..41).map(|ch| at(&x, ch, 2)).sum::<f32>(), 1.0);
    for i in 0..N {
        assert_eq!(
            at(&x, 86, i),
            at(&x, goal.channel(), i),
            "-CF target map, cell {i}"
        );
    }
    // Errors name what is wrong.
    let err = CompactState::build(Variant::Sscnav, goal, CELLS, &obs, None).unwrap_err();
    assert!(err.to_string().contains("needs the completion"), "{err}");
    assert!(CompactState::build(Variant::Cf, goal, CELLS, &obs[1..], None).is_err());
}

#[test]
fn the_geometry_channels_hold_each_cells_offset_from_the_agent() {
    // Channels 83..86 of every state: the agent-frame (right, forward) offset of the point the
    // cell's spatial action moves toward, and its distance, in half map sides.
    let s = state(3);
    let mut x = vec![0f32; Q_IN_CHANNELS * N];
    s.write_q_input(&mut x).unwrap();
    let map = crate::mapping::MapConfig {
        cells: CELLS,
        ..crate::mapping::MapConfig::default()
    };
    let pose = crate::geom::Pose::new(1.5, -2.0, 0.9);
    let win = crate::mapping::AgentWindow::new(&pose, &map);
    let actions = ActionSpace::of(Variant::Sscnav, CELLS);
    let half = map.size_m / 2.0;
    for i in [0, 31, 32 * 16 + 16, 32 * 15 + 15, 777, N - 1] {
        let crate::task::Action::MoveToward { x: wx, z: wz } =
            actions.to_env_action(i, &pose, &map).unwrap()
        else {
            panic!("cell {i}: not a spatial action")
        };
        let (right, forward) = win.to_agent(wx, wz);
        let (r, f, d) = (x[83 * N + i], x[84 * N + i], x[85 * N + i]);
        assert!(
            (r * half - right).abs() < 1e-4,
            "cell {i}: right {r} vs {right}"
        );
        assert!(
            (f * half - forward).abs() < 1e-4,
            "cell {i}: forward {f} vs {forward}"
        );
        assert!((d - (r * r + f * f).sqrt()).abs() < 1e-6);
    }
    // Row 0 is ahead, column 0 to the left; the four cells around the centre are the nearest.
    assert!(x[84 * N] > 0.9 && x[83 * N] < -0.9);
    let nearest = argmax(&x[85 * N..86 * N].iter().map(|d| -d).collect::<Vec<_>>());
    assert_eq!(nearest, 15 * CELLS + 15);
    // The same for every state: not part of what is stored.
    let mut y = vec![0f32; Q_IN_CHANNELS * N];
    state(9).write_q_input(&mut y).unwrap();
    assert_eq!(x[83 * N..], y[83 * N..]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]
    /// The structured Q input stands for exactly the dense expansion (bit for bit), for any
    /// bytes a state may hold (repeated labels and zero probabilities included).
    #[test]
    fn the_structured_q_input_is_the_dense_expansion(
        labels in proptest::collection::vec(0u8..=40, TOP_K * N),
        probs in proptest::collection::vec(any::<u8>(), TOP_K * N),
        conf in proptest::collection::vec(any::<u8>(), N),
        goals in proptest::collection::vec(0u8..41, 1..3),
    ) {
        let mut bytes = labels.clone();
        bytes.extend(&probs);
        bytes.extend(&conf);
        let states: Vec<(&[u8], u8)> = goals.iter().map(|&g| (bytes.as_slice(), g)).collect();
        let sparse = q_input_sparse(&states, CELLS).unwrap().to_dense();
        let per = Q_IN_CHANNELS * N;
        for (b, &(st, g)) in states.iter().enumerate() {
            let mut x = vec![0f32; per];
            write_q_input(st, CELLS, g, &mut x).unwrap();
            prop_assert!(x == sparse[b * per..(b + 1) * per], "sample {} differs", b);
        }
    }
}

/// The stable insertion the compact state was first built with: descending probability,
/// ties to the lower channel.
fn top_k_by_insertion(p: &[f32], n: usize, i: usize) -> [(u8, f32); TOP_K] {
    let mut best = [(0u8, f32::NEG_INFINITY); TOP_K];
    for ch in 0..NUM_CHANNELS {
        let v = p[ch * n + i];
        if v > best[TOP_K - 1].1 {
            let mut j = TOP_K - 1;
            while j > 0 && v > best[j - 1].1 {
                best[j] = best[j - 1];
                j -= 1;
            }
            best[j] = (ch as u8, v);
        }
    }
    best
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    /// The vectorised top-k equals the stable insertion, ties included (values drawn from a
    /// few levels so that ties are common), at every compiled SIMD level; 37 cells leave a
    /// remainder after whole vectors of 4, 8 and 16.
    #[test]
    fn the_vectorised_top_k_equals_the_stable_insertion(
        levels in proptest::collection::vec(0u8..6, NUM_CHANNELS * 37),
    ) {
        use crate::mapping::simd::{Level, capped};
        let n = 37;
        let p: Vec<f32> = levels.iter().map(|&l| f32::from(l) / 5.0).collect();
        for level in [Level::Avx512, Level::Avx2, Level::Baseline] {
            let (bl, bp) = capped(level, || top_k_channels(&p, n));
            for i in 0..n {
                let want = top_k_by_insertion(&p, n, i);
                for j in 0..TOP_K {
                    prop_assert_eq!(
                        (bl[j][i], bp[j][i]), want[j], "{:?}: cell {} rank {}", level, i, j
                    );
                }
            }
        }
    }
}

#[test]
fn the_q_network_gives_the_same_values_on_both_input_paths() {
    for variant in [Variant::Sscnav, Variant::Cf, Variant::Sa] {
        let mut q = QNet::new(&qcfg(variant), 3).unwrap();
        let (s0, s1) = (state(1), state(2));
        let states = [(s0.bytes(), s0.goal()), (s1.bytes(), 5u8)];
        let sparse = q.q_values_of(&q.net_input(&states).unwrap()).unwrap();
        q.set_input_path(crate::nets::InputPath::Dense);
        let dense = q.q_values(&q.input(&states).unwrap()).unwrap();
        let (a, b): (Vec<f32>, Vec<f32>) = (
            sparse.flatten_all().unwrap().to_vec1().unwrap(),
            dense.flatten_all().unwrap().to_vec1().unwrap(),
        );
        let scale = b.iter().fold(1f32, |m, x| m.max(x.abs()));
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert!(
            worst <= 1e-4 * scale,
            "{variant:?}: Q values differ by {worst}"
        );
    }
    let e = q_input_sparse(&[(&[0u8; 10], 0)], CELLS)
        .unwrap_err()
        .to_string();
    assert!(e.contains("10 bytes"), "{e}");
    let st = state(1);
    let e = q_input_sparse(&[(st.bytes(), 41)], CELLS)
        .unwrap_err()
        .to_string();
    assert!(e.contains("goal channel 41"), "{e}");
}

proptest! {
    #[test]
    fn compact_states_round_trip_through_their_bytes(labels in proptest::collection::vec(0u8..=40, N), goal in 0u8..41) {
        let s = CompactState::build(Variant::Cf, Category::from_channel(usize::from(goal) % 40).unwrap(), CELLS, &labels, None).unwrap();
        let back = CompactState::from_bytes(CELLS, s.goal(), s.bytes().to_vec()).unwrap();
        prop_assert_eq!(&back, &s);
        let mut bad = s.bytes().to_vec();
        bad[3] = 41;
        prop_assert!(CompactState::from_bytes(CELLS, s.goal(), bad).is_err());
        prop_assert!(CompactState::from_bytes(CELLS, 41, s.bytes().to_vec()).is_err());
        prop_assert!(CompactState::from_bytes(CELLS, 0, s.bytes()[1..].to_vec()).is_err());
    }
}

#[test]
fn spatial_actions_walk_toward_their_pixel_and_sparse_ones_are_eight() {
    let map = crate::mapping::MapConfig {
        cells: CELLS,
        ..crate::mapping::MapConfig::default_preset()
    };
    let pose = crate::geom::Pose {
        position: [1.0, 0.0, 2.0],
        heading: 0.0,
    };
    let sp = ActionSpace::of(Variant::Sscnav, CELLS);
    assert_eq!(sp.len(), N);
    // Row 0, middle column: straight ahead (heading 0 faces −z), 3 m minus half a cell.
    match sp.to_env_action(CELLS / 2, &pose, &map).unwrap() {
        crate::task::Action::MoveToward { x, z } => {
            assert!((x - (1.0 + 0.5 * 6.0 / 32.0)).abs() < 1e-4, "{x}");
            assert!((z - (2.0 - 3.0 + 0.5 * 6.0 / 32.0)).abs() < 1e-4, "{z}");
        }
        a => panic!("{a:?}"),
    }
    assert!(sp.to_env_action(N, &pose, &map).is_err());
    let sa = ActionSpace::of(Variant::Sa, CELLS);
    assert_eq!(sa.len(), 8);
    assert_eq!(
        sa.to_env_action(3, &pose, &map).unwrap(),
        crate::task::Action::Sparse(3)
    );
}

fn header(
    actor: u32,
    seq: u64,
    episode: u64,
    action: u32,
    reward: f32,
    flags: u8,
) -> TransitionHeader {
    TransitionHeader {
        layout_version: 1,
        actor_id: actor,
        seq,
        episode,
        action,
        reward,
        flags,
        cells: CELLS as u16,
        top_k: TOP_K as u8,
        goal: 2,
        payload_len: state_len(CELLS, TOP_K) as u32,
        ..Default::default()
    }
}

fn bytes_of(v: u8) -> Vec<u8> {
    let mut b = vec![0u8; state_len(CELLS, TOP_K)];
    b[0] = v % 41;
    b
}

#[test]
fn replay_links_successors_counts_gaps_and_forgets_the_oldest() {
    let mut r = ReplayBuffer::new(4, CELLS, 1).unwrap();
    // Actor 0: s0 → s1 (terminal). Actor 1 interleaved: s0, then a gap (seq 1 lost), s2.
    r.push(&header(0, 0, 0, 5, 0.5, 0), &bytes_of(10)).unwrap();
    r.push(&header(1, 0, 0, 6, 0.1, 0), &bytes_of(20)).unwrap();
    assert_eq!(r.len(), 0);
    r.push(
        &header(0, 1, 0, 7, 1.0, FLAG_DONE | FLAG_TERMINAL),
        &bytes_of(11),
    )
    .unwrap();
    assert_eq!(r.len(), 2);
    let t = r.get(0);
    assert_eq!(
        (t.action, t.reward, t.next.map(|n| n[0])),
        (5, 0.5, Some(11))
    );
    assert!(r.get(2).next.is_none());
    r.push(&header(1, 2, 0, 8, 0.2, 0), &bytes_of(22)).unwrap();
    assert_eq!(r.lost(), 1);
    assert_eq!(r.len(), 2, "actor 1's s0 lost its successor");
    // Wrap around: slot 0 (actor 0's s0, complete) is overwritten.
    r.push(&header(1, 3, 0, 9, 0.3, 0), &bytes_of(23)).unwrap();
    assert_eq!(
        r.len(),
        2,
        "-1 for the overwritten s0, +1 for actor 1's s2 → s3"
    );
    let t = r.get(3);
    assert_eq!((t.state[0], t.next.map(|n| n[0])), (22, Some(23)));
    assert!(
        r.push(&header(1, 4, 0, 9, 0.3, 0), &bytes_of(1)[1..])
            .is_err()
    );
}

#[test]
fn n_step_samples_sum_discounted_rewards_along_the_episode_and_stop_where_it_does() {
    let mut r = ReplayBuffer::new(16, CELLS, 1).unwrap();
    // Actor 0: s0 → s1 → s2 → s3 (terminal), actor 1 interleaved: t0 → t1, then t2 is lost
    // and t3 arrives (t1 keeps no successor).
    let g = 0.5f32;
    r.push(&header(0, 0, 0, 1, 1.0, 0), &bytes_of(10)).unwrap(); // slot 0
    r.push(&header(1, 0, 0, 2, 0.1, 0), &bytes_of(20)).unwrap(); // slot 1
    r.push(&header(0, 1, 0, 3, 2.0, 0), &bytes_of(11)).unwrap(); // slot 2
    r.push(&header(1, 1, 0, 4, 0.2, 0), &bytes_of(21)).unwrap(); // slot 3
    r.push(&header(0, 2, 0, 5, 4.0, 0), &bytes_of(12)).unwrap(); // slot 4
    r.push(&header(1, 3, 0, 6, 0.4, 0), &bytes_of(23)).unwrap(); // slot 5
    r.push(
        &header(0, 3, 0, 7, 8.0, FLAG_DONE | FLAG_TERMINAL),
        &bytes_of(13),
    )
    .unwrap(); // slot 6
    let view = |t: Sampled<'_>| {
        (
            t.state[0],
            t.action,
            t.reward,
            t.next.map(|n| n[0]),
            t.steps,
        )
    };
    // One step is `get`.
    assert_eq!(view(r.get_n(0, 1, g)), view(r.get(0)));
    assert_eq!(view(r.get(0)), (10, 1, 1.0, Some(11), 1));
    // Three steps from s0: 1 + 0.5·2 + 0.25·4, bootstrapping from s3.
    assert_eq!(view(r.get_n(0, 3, g)), (10, 1, 3.0, Some(13), 3));
    // Five steps from s0: the episode ends after four (no bootstrap).
    assert_eq!(view(r.get_n(0, 5, g)), (10, 1, 4.0, None, 4));
    // From s2 with three: 4 + 0.5·8, terminal.
    assert_eq!(view(r.get_n(4, 3, g)), (12, 5, 8.0, None, 2));
    // Actor 1: t0 → t1, whose successor was lost: two steps asked, one step taken,
    // bootstrapping from t1.
    assert_eq!(view(r.get_n(1, 2, g)), (20, 2, 0.1, Some(21), 1));
    // The actors' chains do not mix.
    assert_eq!(view(r.get_n(2, 2, g)), (11, 3, 4.0, Some(13), 2));
}

#[test]
fn replay_sampling_is_determined_by_the_seed() {
    let fill = |seed: u64| {
        let mut r = ReplayBuffer::new(64, CELLS, seed).unwrap();
        for i in 0..50u64 {
            let flags = if i % 10 == 9 {
                FLAG_DONE | FLAG_TERMINAL
            } else {
                0
            };
            r.push(
                &header(0, i, i / 10, i as u32, 0.0, flags),
                &bytes_of(i as u8),
            )
            .unwrap();
        }
        assert_eq!(r.len(), 50);
        (0..5).map(|_| r.sample(8).unwrap()).collect::<Vec<_>>()
    };
    assert_eq!(fill(3), fill(3));
    assert_ne!(fill(3), fill(4));
    let mut r = ReplayBuffer::new(8, CELLS, 0).unwrap();
    assert!(r.sample(1).is_none());
}

#[test]
fn the_loss_reaches_only_the_taken_action() {
    let q = Var::from_tensor(
        &Tensor::from_vec(
            (0..12).map(|i| i as f32 * 0.1).collect::<Vec<_>>(),
            (2, 6),
            &Device::Cpu,
        )
        .unwrap(),
    )
    .unwrap();
    let a = Tensor::from_vec(vec![4u32, 1], (2, 1), &Device::Cpu).unwrap();
    let y = Tensor::from_vec(vec![0.0f32, 10.0], 2, &Device::Cpu).unwrap();
    let loss = dqn_loss(q.as_tensor(), &a, &y).unwrap();
    // Huber: sample 0 error 0.4 (quadratic, 0.08), sample 1 error −9.3 (linear, 8.8).
    let l = loss.to_scalar::<f32>().unwrap();
    assert!((l - (0.08 + 8.8) / 2.0).abs() < 1e-5, "{l}");
    let g = loss.backward().unwrap();
    let g = g.get(q.as_tensor()).unwrap().to_vec2::<f32>().unwrap();
    for (b, row) in g.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            let want = match (b, j) {
                (0, 4) => 0.4 / 2.0,
                (1, 1) => -1.0 / 2.0,
                _ => 0.0,
            };
            assert!((v - want).abs() < 1e-6, "grad[{b}][{j}] = {v}, want {want}");
        }
    }
}

#[test]
fn double_dqn_targets_use_the_online_argmax_valued_by_the_target_net() {
    let mut tr = DqnTrainer::new(&qcfg(Variant::Sscnav), dcfg(), 11).unwrap();
    let (s0, s1, s2) = (state(1), state(2), state(3));
    // One update so that the online and target networks differ.
    let b = [Sampled {
        state: s0.bytes(),
        goal: s0.goal(),
        action: 17,
        reward: 1.0,
        next: Some(s1.bytes()),
        steps: 1,
    }];
    tr.update(&b).unwrap();
    let batch = [
        Sampled {
            state: s0.bytes(),
            goal: s0.goal(),
            action: 3,
            reward: 0.5,
            next: Some(s1.bytes()),
            steps: 1,
        },
        Sampled {
            state: s1.bytes(),
            goal: s1.goal(),
            action: 4,
            reward: -0.25,
            next: None,
            steps: 1,
        },
        Sampled {
            state: s1.bytes(),
            goal: s1.goal(),
            action: 5,
            reward: 0.0,
            next: Some(s2.bytes()),
            steps: 1,
        },
    ];
    let y = tr.targets(&batch).unwrap();
    let by_hand = |r: f32, next: &CompactState| {
        let qo = tr.online().q_of_state(next).unwrap();
        let qt = tr.target().q_of_state(next).unwrap();
        r + 0.9 * qt[argmax(&qo)]
    };
    assert!(
        (y[0] - by_hand(0.5, &s1)).abs() < 1e-5,
        "{} vs {}",
        y[0],
        by_hand(0.5, &s1)
    );
    assert_eq!(y[1], -0.25, "terminal: no bootstrap");
    assert!((y[2] - by_hand(0.0, &s2)).abs() < 1e-5);
    let qo = tr.online().q_of_state(&s1).unwrap();
    let qt = tr.target().q_of_state(&s1).unwrap();
    assert_ne!(qo, qt, "the update changed the online network only");
}

#[test]
fn an_n_step_target_discounts_its_bootstrap_by_gamma_to_the_steps_it_spans() {
    let tr = DqnTrainer::new(&qcfg(Variant::Sscnav), dcfg(), 11).unwrap();
    let (s0, s1) = (state(1), state(2));
    let sample = |steps: u32| Sampled {
        state: s0.bytes(),
        goal: s0.goal(),
        action: 3,
        reward: 0.5,
        next: Some(s1.bytes()),
        steps,
    };
    let y = tr.targets(&[sample(1), sample(3)]).unwrap();
    let qo = tr.online().q_of_state(&s1).unwrap();
    let v = tr.target().q_of_state(&s1).unwrap()[argmax(&qo)];
    assert!((y[0] - (0.5 + 0.9 * v)).abs() < 1e-5, "{y:?} {v}");
    assert!((y[1] - (0.5 + 0.729 * v)).abs() < 1e-5, "{y:?} {v}");
    assert!(
        v.abs() > 1e-3,
        "a zero value would not tell the discounts apart"
    );
}

#[test]
fn a_tiny_q_net_learns_the_rewarded_pixel_of_a_one_step_problem() {
    let mut tr = DqnTrainer::new(
        &qcfg(Variant::Sscnav),
        DqnConfig {
            gamma: 0.9,
            learning_rate: 3e-3,
            target_update: 10,
        },
        5,
    )
    .unwrap();
    let s = state(9);
    let good = 3 * CELLS + 20;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(2);
    // Batches of 16: 4 × the rewarded pixel, 6 of its neighbours (the hard negatives of a
    // smooth network), 6 anywhere; all terminal (a one-step problem).
    for _ in 0..150 {
        let batch: Vec<Sampled<'_>> = (0..16)
            .map(|k| {
                let a = match k {
                    0..4 => good,
                    4..10 => {
                        let dr = rand::Rng::random_range(&mut rng, -3i64..=3);
                        let dc = rand::Rng::random_range(&mut rng, -3i64..=3);
                        (good as i64 + dr * CELLS as i64 + dc) as usize
                    }
                    _ => rand::Rng::random_range(&mut rng, 0..N),
                };
                Sampled {
                    state: s.bytes(),
                    goal: s.goal(),
                    action: a as u32,
                    reward: if a == good { 1.0 } else { 0.0 },
                    next: None,
                    steps: 1,
                }
            })
            .collect();
        tr.update(&batch).unwrap();
    }
    let q = tr.online().q_of_state(&s).unwrap();
    assert_eq!(
        argmax(&q),
        good,
        "Q at the good pixel {} vs max elsewhere {}",
        q[good],
        {
            let mut o = q.clone();
            o[good] = f32::NEG_INFINITY;
            o[argmax(&o)]
        }
    );
}

#[test]
fn checkpoints_round_trip_and_another_preset_or_variant_is_refused() {
    let dir = std::env::temp_dir().join(format!("sscnav-dqn-ckpt-{}", std::process::id()));
    let path = dir.join("checkpoint.safetensors");
    let mut tr = DqnTrainer::new(&qcfg(Variant::Sscnav), dcfg(), 1).unwrap();
    let (s0, s1) = (state(1), state(2));
    let b = [Sampled {
        state: s0.bytes(),
        goal: s0.goal(),
        action: 9,
        reward: 1.0,
        next: Some(s1.bytes()),
        steps: 1,
    }];
    tr.update(&b).unwrap();
    tr.update(&b).unwrap();
    let q_saved = tr.online().q_of_state(&s1).unwrap();
    let extra = BTreeMap::from([("transitions".to_string(), "77".to_string())]);
    tr.save(&path, &extra).unwrap();
    let mut back = DqnTrainer::new(&qcfg(Variant::Sscnav), dcfg(), 2).unwrap();
    let meta = back.load(&path).unwrap();
    assert_eq!(meta["transitions"], "77");
    assert_eq!(back.updates(), 2);
    assert_eq!(
        back.online().q_of_state(&s0).unwrap(),
        tr.online().q_of_state(&s0).unwrap()
    );
    assert_eq!(
        back.target().q_of_state(&s0).unwrap(),
        tr.target().q_of_state(&s0).unwrap()
    );
    // The same next update from both: Adam's moments came back too.
    let a = tr.update(&b).unwrap();
    let c = back.update(&b).unwrap();
    assert_eq!(a, c);
    assert_eq!(
        back.online().q_of_state(&s1).unwrap(),
        tr.online().q_of_state(&s1).unwrap()
    );
    // Another preset / variant: refused naming the metadata key.
    let mut paper = DqnTrainer::new(
        &QConfig {
            preset: Preset::Paper,
            ..qcfg(Variant::Sscnav)
        },
        dcfg(),
        1,
    )
    .unwrap();
    let err = paper.load(&path).unwrap_err().to_string();
    assert!(
        err.contains("\"preset\"") && err.contains("checkpoint.safetensors"),
        "{err}"
    );
    let mut sa = DqnTrainer::new(&qcfg(Variant::Sa), dcfg(), 1).unwrap();
    let err = sa.load(&path).unwrap_err().to_string();
    assert!(err.contains("\"variant\""), "{err}");
    // The eval agent's loader takes the online network out of the checkpoint.
    let q = QNet::new(&qcfg(Variant::Sscnav), 9).unwrap();
    assert_eq!(q.load_file(&path).unwrap(), 2);
    assert_eq!(q.q_of_state(&s1).unwrap(), q_saved);
    // Files of another kind say what they are and what was needed.
    let comp = dir.join("completion.safetensors");
    let ccfg = crate::completion::CompletionConfig {
        preset: Preset::Default,
        cells: CELLS,
        backend: crate::nets::ConvBackend::Fast,
    };
    let (nets, vm) = crate::completion::CompletionNets::init(&ccfg).unwrap();
    nets.save(&vm, &comp, &BTreeMap::new()).unwrap();
    let err = q.load_file(&comp).unwrap_err().to_string();
    assert!(
        err.contains("completion + confidence checkpoint") && err.contains("Q-network weights"),
        "{err}"
    );
    let err = tr.load(&comp).unwrap_err().to_string();
    assert!(
        err.contains("completion + confidence") && err.contains("learner checkpoint"),
        "{err}"
    );
    let blob = dir.join("q.safetensors");
    std::fs::write(&blob, q.to_blob(2).unwrap()).unwrap();
    let Err(err) = crate::completion::CompletionNets::load(&ccfg, &blob) else {
        panic!("Q weights loaded as completion weights");
    };
    let err = err.to_string();
    assert!(
        err.contains("this is Q-network weights") && err.contains("completion"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn weight_blobs_round_trip_and_are_checked() {
    let a = QNet::new(&qcfg(Variant::Sscnav), 1).unwrap();
    let b = QNet::new(&qcfg(Variant::Sscnav), 2).unwrap();
    let s = state(4);
    assert_ne!(a.q_of_state(&s).unwrap(), b.q_of_state(&s).unwrap());
    let again = QNet::new(&qcfg(Variant::Sscnav), 1).unwrap();
    assert_eq!(
        a.q_of_state(&s).unwrap(),
        again.q_of_state(&s).unwrap(),
        "init is seeded"
    );
    let blob = a.to_blob(42).unwrap();
    assert_eq!(b.load_blob(&blob, Path::new("msg")).unwrap(), 42);
    assert_eq!(a.q_of_state(&s).unwrap(), b.q_of_state(&s).unwrap());
    let sa = QNet::new(&qcfg(Variant::Sa), 1).unwrap();
    assert_eq!(sa.q_of_state(&s).unwrap().len(), 8);
    let err = sa
        .load_blob(&blob, Path::new("msg"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("\"variant\"") && err.contains("msg"), "{err}");
    let err = b
        .load_blob(&blob[..blob.len() / 2], Path::new("msg"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("not a valid safetensors"), "{err}");
}

#[test]
fn a_resumed_replay_counts_what_its_predecessor_missed() {
    let mut r = ReplayBuffer::new(8, CELLS, 1).unwrap();
    for seq in 0..3 {
        r.push(&header(0, seq, 0, 1, 0.0, 0), &bytes_of(seq as u8))
            .unwrap();
    }
    r.push(&header(2, 0, 0, 1, 0.0, 0), &bytes_of(9)).unwrap();
    let next = r.next_seqs();
    assert_eq!(next, BTreeMap::from([(0, 3), (2, 1)]));
    // A learner killed after its checkpoint; the resumed one sees actor 0 at seq 10 (seqs
    // 3..10 were lost: received after the checkpoint, in the dead buffer, or sent while no
    // learner listened), actor 2 restarted (seq 0 again: a new count), actor 5 new.
    let mut resumed = ReplayBuffer::new(8, CELLS, 1).unwrap();
    resumed.resume_accounting(4, &next);
    assert_eq!(
        resumed.next_seqs(),
        next,
        "the expectations survive until used"
    );
    resumed
        .push(&header(0, 10, 0, 1, 0.0, 0), &bytes_of(1))
        .unwrap();
    resumed
        .push(&header(2, 0, 0, 1, 0.0, 0), &bytes_of(1))
        .unwrap();
    resumed
        .push(&header(5, 0, 0, 1, 0.0, 0), &bytes_of(1))
        .unwrap();
    assert_eq!(resumed.lost(), 4 + 7);
    resumed
        .push(&header(0, 11, 0, 1, 0.0, 0), &bytes_of(1))
        .unwrap();
    assert_eq!(
        resumed.lost(),
        11,
        "only the first message after resuming counts the gap"
    );
    // An actor first heard of at its message 3 (it began after the checkpoint): 0..3 missed.
    resumed
        .push(&header(7, 3, 0, 1, 0.0, 0), &bytes_of(1))
        .unwrap();
    assert_eq!(resumed.lost(), 14);
    assert_eq!(
        resumed.next_seqs(),
        BTreeMap::from([(0, 12), (2, 1), (5, 1), (7, 4)])
    );
}

#[test]
fn a_waypoint_decision_discounts_the_next_by_gamma_to_its_span() {
    let mut r = ReplayBuffer::new(16, CELLS, 1).unwrap();
    let with_span = |mut h: TransitionHeader, k: u32| {
        h.env_steps = k;
        h
    };
    // s0 spans 3 env steps, s1 spans 2, s2 (terminal) 1.
    r.push(&with_span(header(0, 0, 0, 1, 1.0, 0), 3), &bytes_of(10))
        .unwrap();
    r.push(&with_span(header(0, 1, 0, 2, 2.0, 0), 2), &bytes_of(11))
        .unwrap();
    r.push(
        &with_span(header(0, 2, 0, 3, 4.0, FLAG_DONE | FLAG_TERMINAL), 1),
        &bytes_of(12),
    )
    .unwrap();
    let g = 0.5f32;
    let one = r.get(0);
    assert_eq!(
        (one.reward, one.steps, one.next.map(|n| n[0])),
        (1.0, 3, Some(11))
    );
    // Two messages: 1 + 0.5³·2, bootstrapping after 3 + 2 env steps.
    let two = r.get_n(0, 2, g);
    assert_eq!(
        (two.reward, two.steps, two.next.map(|n| n[0])),
        (1.25, 5, Some(12))
    );
    // Three: the episode ends (no bootstrap): 1 + 0.5³·2 + 0.5⁵·4.
    let three = r.get_n(0, 3, g);
    assert_eq!((three.reward, three.next), (1.375, None));
    // A header without a span (0) is one step, as the paper's transitions.
    let mut r = ReplayBuffer::new(4, CELLS, 1).unwrap();
    r.push(&header(0, 0, 0, 1, 1.0, 0), &bytes_of(1)).unwrap();
    r.push(
        &header(0, 1, 0, 1, 1.0, FLAG_DONE | FLAG_TERMINAL),
        &bytes_of(2),
    )
    .unwrap();
    assert_eq!(r.get(0).steps, 1);
}

#[test]
fn the_large_margin_loss_is_zero_once_the_demonstration_leads_by_its_margin() {
    use super::train::{DemoLoss, margin_loss, margins};
    let space = ActionSpace::Spatial { cells: 4 };
    let dl = DemoLoss {
        td_weight: 1.0,
        margin_weight: 1.0,
        margin: 0.8,
        radius: 2.0,
    };
    let mut l = vec![0f32; 16];
    margins(&space, 5, &dl, &mut l);
    // 0 at the demonstrated pixel (1, 1), half the margin one pixel away, the full margin
    // from two pixels on.
    assert_eq!(l[5], 0.0);
    assert!((l[6] - 0.4).abs() < 1e-6 && (l[4] - 0.4).abs() < 1e-6);
    assert!((l[15] - 0.8).abs() < 1e-6);
    let q = |v: Vec<f32>| Tensor::from_vec(v, (1, 16), &Device::Cpu).unwrap();
    let loss = |v: Vec<f32>| {
        margin_loss(&q(v), &[5], &space, &dl)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    };
    // All equal: the loss is the largest margin.
    assert!((loss(vec![0.0; 16]) - 0.8).abs() < 1e-6);
    // The demonstration ahead of everything by more than the margin: no loss.
    let mut v = vec![0.0; 16];
    v[5] = 1.0;
    assert!(loss(v).abs() < 1e-6);
    // Ahead by less: the shortfall against the worst violator.
    let mut v = vec![0.0; 16];
    v[5] = 0.5;
    assert!((loss(v) - 0.3).abs() < 1e-6);
    // Sparse actions: a flat margin.
    let mut l = vec![0f32; 8];
    margins(&ActionSpace::Sparse, 2, &dl, &mut l);
    assert_eq!(l.iter().filter(|&&x| x == 0.8).count(), 7);
}

#[test]
fn pretraining_on_demonstrations_makes_the_demonstrated_action_the_greedy_one() {
    use super::train::DemoLoss;
    let mut t = DqnTrainer::new(&qcfg(Variant::Cf), dcfg(), 3).unwrap();
    let mut r = ReplayBuffer::new(8, CELLS, 1).unwrap();
    // Two terminal demonstrations from two states, each with its own demonstrated pixel.
    let plane = |v: u8| {
        let mut b = vec![0u8; state_len(CELLS, TOP_K)];
        b[..N].fill(v);
        b
    };
    r.push(
        &header(0, 0, 0, 100, 1.0, FLAG_DONE | FLAG_TERMINAL),
        &plane(3),
    )
    .unwrap();
    // Another target too: its goal plane tells the two states apart at once.
    let mut h = header(0, 1, 1, 900, 1.0, FLAG_DONE | FLAG_TERMINAL);
    h.goal = 5;
    r.push(&h, &plane(20)).unwrap();
    let dl = DemoLoss {
        td_weight: 0.0,
        margin_weight: 1.0,
        margin: 0.8,
        radius: 3.0,
    };
    let batch = [r.get(0), r.get(1)];
    for _ in 0..150 {
        t.update_mixed(&batch, 2, &dl).unwrap();
    }
    for (s, want) in [(r.get(0), 100), (r.get(1), 900)] {
        let x = t.online().net_input(&[(s.state, s.goal)]).unwrap();
        let q = t
            .online()
            .q_values_of(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let best = argmax(&q);
        let (br, bc, wr, wc) = (best / CELLS, best % CELLS, want / CELLS, want % CELLS);
        let d = ((br as f32 - wr as f32).powi(2) + (bc as f32 - wc as f32).powi(2)).sqrt();
        assert!(d <= 3.0, "greedy pixel {best}, demonstrated {want}");
    }
}
