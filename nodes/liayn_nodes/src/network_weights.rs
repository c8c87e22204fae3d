//! A network's parameters (liayn_core's [`ParamSet`]) as the named tensors of a
//! `liayn_msgs/Weights` message, and back: the method's side of the weights codec, which
//! itself ([`liayn_transport::weights`]) knows messages and tensors only.

use candle_core::{DType, Tensor as CandleTensor};
use liayn_core::nets::ParamSet;
use liayn_transport::weights::check_layout;
use liayn_transport::{Layout, NamedTensor, ReceivedWeights, WeightsDecoder, WeightsError};

/// The layout of a network's parameters (its [`ParamSet`] names and shapes).
pub fn layout_of(params: &ParamSet) -> Layout {
    Layout::new(
        params
            .names()
            .iter()
            .zip(params.vars())
            .map(|(n, v)| (n.clone(), v.dims().to_vec())),
    )
}

/// The named `f32` tensors of `params`, in their order (values converted from the
/// parameters' dtype), for set `set`.
pub fn tensors_of(params: &ParamSet, set: &str) -> Result<Vec<NamedTensor>, WeightsError> {
    params
        .names()
        .iter()
        .zip(params.vars())
        .map(|(name, var)| {
            let data = var
                .as_tensor()
                .flatten_all()
                .and_then(|x| x.to_dtype(DType::F32))
                .and_then(|x| x.to_vec1::<f32>())
                .map_err(|e| WeightsError::Tensor {
                    set: set.to_owned(),
                    tensor: name.clone(),
                    reason: e.to_string(),
                })?;
            Ok(NamedTensor::new(name.clone(), var.dims().to_vec(), data))
        })
        .collect()
}

/// A decoder of set `set` whose weights are to be loaded into `params`.
pub fn decoder_for(set: impl Into<String>, params: &ParamSet) -> WeightsDecoder {
    WeightsDecoder::new(set, layout_of(params))
}

/// Writes the values of `w` into `params` (same names and shapes, any dtype and device).
pub fn load_into(w: &ReceivedWeights, params: &ParamSet) -> Result<(), WeightsError> {
    let want = layout_of(params);
    let got = Layout::of_tensors(&w.tensors);
    check_layout(&w.name, w.version, &want, &got)?;
    for (var, t) in params.vars().iter().zip(&w.tensors) {
        CandleTensor::from_slice(&t.data, t.shape.as_slice(), var.device())
            .and_then(|x| x.to_dtype(var.dtype()))
            .and_then(|x| var.set(&x))
            .map_err(|e| WeightsError::Tensor {
                set: w.name.clone(),
                tensor: t.name.clone(),
                reason: e.to_string(),
            })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use liayn_core::nets::{Discriminator, DiscriminatorConfig};
    use liayn_msgs::builtin_interfaces::Time;
    use liayn_transport::{Counters, WeightsEncoder};
    use rand::SeedableRng;

    const COUNTERS: Counters = Counters {
        learner_step: 7,
        env_steps: 70,
    };

    #[test]
    fn a_network_round_trips_through_its_param_set() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let cfg = DiscriminatorConfig::paper(5);
        let source = Discriminator::new(cfg.clone(), DType::F32, &Device::Cpu, &mut rng).unwrap();
        let target = Discriminator::new(cfg, DType::F32, &Device::Cpu, &mut rng).unwrap();
        assert_ne!(source.params().to_flat().unwrap(), target.params().to_flat().unwrap());
        let mut enc = WeightsEncoder::new("discriminator");
        let encode = |enc: &mut WeightsEncoder| {
            enc.encode(tensors_of(source.params(), "discriminator").unwrap(), COUNTERS, Time::default())
                .unwrap()
        };
        let msg = encode(&mut enc);
        assert_eq!(msg.tensors.len(), source.params().names().len());
        let mut dec = decoder_for("discriminator", target.params());
        load_into(&dec.decode(msg).unwrap(), target.params()).unwrap();
        assert_eq!(source.params().to_flat().unwrap(), target.params().to_flat().unwrap());
        // Loading into a network of another shape is refused.
        let other = Discriminator::new(DiscriminatorConfig::paper(4), DType::F32, &Device::Cpu, &mut rng).unwrap();
        let w = decoder_for("discriminator", source.params()).decode(encode(&mut enc)).unwrap();
        let err = load_into(&w, other.params()).unwrap_err();
        assert!(
            matches!(err, WeightsError::Shape { ref tensor, .. } if tensor == "l0.weight"),
            "{err}"
        );
    }
}
