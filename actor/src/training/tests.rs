use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::AllocationStrategy;
use sscnav_common::dqn::qnet::{QConfig, QNet};
use sscnav_common::ipc::learner_to_actor::{
    WEIGHTS_LAYOUT_VERSION, WeightsHeader, weights_service,
};
use sscnav_common::ipc::{RunPrefix, create_node, preset_code, remove_run_files, variant_code};
use sscnav_common::nets::{ConvBackend, Preset};
use sscnav_common::runfile::Variant;

use super::ports::{ActorPorts, IpcWeights};
use crate::agents::dqn::WeightsSource;

fn cfg() -> QConfig {
    QConfig {
        preset: Preset::Default,
        variant: Variant::Sscnav,
        cells: 32,
        backend: ConvBackend::Fast,
    }
}

#[test]
fn broadcast_weights_load_and_a_message_of_another_version_or_preset_is_refused() {
    let prefix = RunPrefix::unique("weights");
    {
        let learner = create_node(&prefix, "learner").unwrap();
        let publisher = weights_service(&learner, "w")
            .unwrap()
            .publisher_builder()
            .initial_max_slice_len(1 << 16)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .unwrap();
        let (_ports, sub) = ActorPorts::open(&prefix, "w", 0, 32).unwrap();
        let mut source = IpcWeights::new(sub, cfg(), "w");
        let trained = QNet::new(&cfg(), 1).unwrap();
        let actor_q = QNet::new(&cfg(), 2).unwrap();
        let send = |h: WeightsHeader, blob: &[u8]| {
            publisher.update_connections().unwrap();
            let mut s = publisher.loan_slice_uninit(blob.len()).unwrap();
            *s.user_header_mut() = h;
            s.write_from_slice(blob).send().unwrap();
        };
        let blob = trained.to_blob(5).unwrap();
        let good = WeightsHeader {
            layout_version: WEIGHTS_LAYOUT_VERSION,
            preset: preset_code(Preset::Default),
            variant: variant_code(Variant::Sscnav),
            cells: 32,
            updates: 5,
            transitions: 40,
            blob_len: blob.len() as u64,
        };
        assert_eq!(source.poll(&actor_q).unwrap(), None);
        send(good, &blob);
        assert_eq!(source.poll(&actor_q).unwrap(), Some((5, 40)));
        assert_eq!(actor_q.tensors().len(), trained.tensors().len());
        let x = actor_q.input(&[(&vec![0u8; 9 * 32 * 32], 3)]).unwrap();
        assert_eq!(
            actor_q.q_values(&x).unwrap().to_vec2::<f32>().unwrap(),
            trained.q_values(&x).unwrap().to_vec2::<f32>().unwrap()
        );
        assert_eq!(source.poll(&actor_q).unwrap(), None, "nothing new");
        for (bad, what) in [
            (
                WeightsHeader {
                    layout_version: 2,
                    updates: 6,
                    ..good
                },
                "layout_version 2",
            ),
            (
                WeightsHeader {
                    preset: preset_code(Preset::Paper),
                    updates: 7,
                    ..good
                },
                "preset",
            ),
        ] {
            send(bad, &blob);
            let err = source.poll(&actor_q).unwrap_err().to_string();
            assert!(
                err.contains(what) && err.contains("sscnav/w/weights"),
                "{err}"
            );
        }
    }
    remove_run_files(&prefix).unwrap();
}
