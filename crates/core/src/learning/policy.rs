//! Choosing the next push: the near-greedy active-learning rule of thesis §4.1.2 (Algorithm 3,
//! line 2, after the Intelligent Adaptive Curiosity of Oudeyer et al.).
//!
//! A set of candidate actions (1000 by default) is drawn from the scene's action space. With
//! probability ε one of them is returned at random; otherwise the candidates are routed to
//! their regions and one from the region with the highest intrinsic reward is returned: its
//! learning progress by default ([`super::progress`]), or as in the thesis the normErrorL of its
//! input quantizer (Def. 15). ε = 1 is plain online learning with random
//! actions; the thesis used ε = 0.3. For a learner's first [`PolicyParams::warmup`] trials ε is
//! 1 ([`PolicyParams::epsilon_after`]): progress needs errors to compare.
//!
//! Readings where the thesis is silent:
//! - A region without a reward yet (no quantizer trained) counts as more rewarding than any
//!   trained one: nothing is known there.
//! - Among the candidates of the chosen region, the first drawn is returned; since the draws
//!   are uniform, this is a uniform choice within the region. With `within = uncertain`
//!   (issue 11) the caller scores the candidates ([`super::uncertainty`]) and the greedy
//!   choice takes the region's highest-scored one instead; the random choice stays uniform.
//! - Equal rewards go to the lowest region id, so that the choice is reproducible.
use std::collections::HashMap;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::progress::{ProgressParams, RewardKind};
use super::regions::RegionId;

/// Whether a choice was the exploratory random one or the greedy one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Random,
    Greedy,
}

/// Which candidate was chosen and why.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    /// Index into the candidate list.
    pub candidate: usize,
    pub region: RegionId,
    pub mode: Mode,
    /// The chosen region's reward at the time of the choice, if it had one.
    pub reward: Option<f64>,
}

/// How the greedy choice picks among the candidates of its region.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Within {
    /// The first drawn: uniform within the region (the thesis).
    #[default]
    Uniform,
    /// The one whose outcome the nearest learnt pushes predict worst ([`super::uncertainty`]),
    /// where the caller can score candidates; uniform elsewhere.
    Uncertain,
}

/// Parameters of the rule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PolicyParams {
    /// Probability of a random action (thesis: 0.3; 1 = online random learning).
    pub epsilon: f64,
    /// Number of candidate actions drawn per choice (thesis: 1000).
    pub candidates: usize,
    /// The reward the greedy choice maximises: learning progress (default) or normErrorL.
    pub reward: RewardKind,
    pub progress: ProgressParams,
    /// How the greedy choice picks within its region.
    pub within: Within,
    /// Learnt pushes a candidate's score looks at (`within = uncertain`).
    pub neighbours: usize,
    /// Trials learnt before the greedy choice starts: until then every push is random (ε = 1).
    /// A region's learning progress is a difference of means over its last prequential errors,
    /// and with a few trials per region it is noise: on the deterministic scene the greedy
    /// choice lost to random pushes at 100 trials with any ε (README, issue 11). 0: greedy from
    /// the first trial.
    pub warmup: usize,
}

impl PolicyParams {
    /// The probability of a random push for a learner that has learnt `trials` trials.
    pub fn epsilon_after(&self, trials: usize) -> f64 {
        if trials < self.warmup {
            1.0
        } else {
            self.epsilon
        }
    }
}

impl Default for PolicyParams {
    fn default() -> Self {
        PolicyParams {
            epsilon: 0.3,
            candidates: 1000,
            reward: RewardKind::default(),
            progress: ProgressParams::default(),
            within: Within::default(),
            neighbours: 5,
            warmup: 100,
        }
    }
}

/// Chooses among candidates already routed to their regions (`candidate_regions[k]` is the
/// region of candidate k). `reward(region, share)` is the region's reward, `None` if it has
/// none yet; `share` is the fraction of the candidates that fall in the region, which, the
/// candidates being drawn uniformly, estimates its share of the action space.
/// Returns `None` only for an empty candidate list.
pub fn choose(
    candidate_regions: &[RegionId],
    reward: impl Fn(RegionId, f64) -> Option<f64>,
    epsilon: f64,
    rng: &mut impl Rng,
) -> Option<Choice> {
    choose_scored(candidate_regions, reward, None, epsilon, rng)
}

/// [`choose`], with the greedy choice taking the highest `score(k)` among its region's
/// candidates (ties: the first drawn) when a score is given.
pub fn choose_scored(
    candidate_regions: &[RegionId],
    reward: impl Fn(RegionId, f64) -> Option<f64>,
    score: Option<&dyn Fn(usize) -> f64>,
    epsilon: f64,
    rng: &mut impl Rng,
) -> Option<Choice> {
    if candidate_regions.is_empty() {
        return None;
    }
    // Each region's share of the uniform candidates: its share of the action space.
    let mut counts: HashMap<RegionId, usize> = HashMap::new();
    for &r in candidate_regions {
        *counts.entry(r).or_default() += 1;
    }
    let all = candidate_regions.len() as f64;
    let reward = |r: RegionId| reward(r, counts.get(&r).copied().unwrap_or(0) as f64 / all);
    // Draw the coin even when ε is 0 or 1, so that the random stream does not depend on ε.
    let explore = rng.random::<f64>() < epsilon;
    let pick = rng.random_range(0..candidate_regions.len());
    if explore {
        let region = candidate_regions[pick];
        return Some(Choice {
            candidate: pick,
            region,
            mode: Mode::Random,
            reward: reward(region),
        });
    }
    // Rank: untrained regions first, then by reward, then by lower id.
    let key = |r: RegionId| match reward(r) {
        None => (1u8, f64::INFINITY),
        Some(v) => (0u8, v),
    };
    let mut best: Option<(usize, RegionId, (u8, f64))> = None;
    for (k, &region) in candidate_regions.iter().enumerate() {
        let kr = key(region);
        let better = match &best {
            None => true,
            Some((_, br, bk)) => {
                kr.0 > bk.0 || (kr.0 == bk.0 && (kr.1 > bk.1 || (kr.1 == bk.1 && region < *br)))
            }
        };
        if better {
            best = Some((k, region, kr));
        }
    }
    let (mut candidate, region, _) = best?;
    if let Some(score) = score {
        let mut top = score(candidate);
        for (k, &r) in candidate_regions.iter().enumerate().skip(candidate + 1) {
            if r == region {
                let s = score(k);
                if s > top {
                    top = s;
                    candidate = k;
                }
            }
        }
    }
    Some(Choice {
        candidate,
        region,
        mode: Mode::Greedy,
        reward: reward(region),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn epsilon_zero_always_picks_the_most_rewarding_region() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let rewards = [0.5, 2.5, 1.0];
        for _ in 0..200 {
            let regions: Vec<RegionId> = (0..30).map(|_| rng.random_range(0..3)).collect();
            if !regions.contains(&1) {
                continue;
            }
            let c = choose(&regions, |r, _| Some(rewards[r]), 0.0, &mut rng).unwrap();
            assert_eq!(c.region, 1);
            assert_eq!(c.mode, Mode::Greedy);
            assert_eq!(regions[c.candidate], 1);
            assert_eq!(c.reward, Some(2.5));
        }
    }

    #[test]
    fn the_reward_sees_each_region_share_of_the_candidates() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        // Region 0 holds 3 of the 4 candidates, region 1 one.
        let regions = [0, 0, 1, 0];
        let c = choose(&regions, |_, share| Some(-share), 0.0, &mut rng).unwrap();
        assert_eq!((c.region, c.reward), (1, Some(-0.25)));
        let c = choose(&regions, |_, share| Some(share), 0.0, &mut rng).unwrap();
        assert_eq!((c.region, c.reward), (0, Some(0.75)));
    }

    #[test]
    fn untrained_regions_come_first() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let regions = [0, 1, 2, 1];
        let c = choose(&regions, |r, _| (r != 2).then_some(9.0), 0.0, &mut rng).unwrap();
        assert_eq!((c.region, c.candidate, c.reward), (2, 2, None));
    }

    #[test]
    fn a_score_picks_within_the_chosen_region_only() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let regions = [0, 1, 1, 0, 1, 0];
        let score = |k: usize| [9.0, 1.0, 3.0, 99.0, 2.0, 7.0][k];
        // Region 1 has the best reward; its candidates 1, 2, 4 score 1, 3, 2.
        let c =
            choose_scored(&regions, |r, _| Some(r as f64), Some(&score), 0.0, &mut rng).unwrap();
        assert_eq!((c.region, c.candidate), (1, 2));
        // Without a score: the first drawn of the region.
        let c = choose(&regions, |r, _| Some(r as f64), 0.0, &mut rng).unwrap();
        assert_eq!((c.region, c.candidate), (1, 1));
        // The random choice ignores the score.
        let picks: Vec<usize> = (0..60)
            .map(|_| {
                choose_scored(&regions, |r, _| Some(r as f64), Some(&score), 1.0, &mut rng)
                    .unwrap()
                    .candidate
            })
            .collect();
        assert!(picks.iter().any(|&k| k != 3), "{picks:?}");
    }

    #[test]
    fn epsilon_one_is_uniform_over_candidates() {
        // 18 equally likely candidates; over 18 000 draws each count should be near 1000
        // (binomial s.d. ≈ 31; 5 s.d. bound).
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let regions: Vec<RegionId> = (0..18).collect();
        let mut counts = [0usize; 18];
        for _ in 0..18_000 {
            let c = choose(&regions, |r, _| Some(r as f64), 1.0, &mut rng).unwrap();
            assert_eq!(c.mode, Mode::Random);
            counts[c.candidate] += 1;
        }
        for &n in &counts {
            assert!((845..=1155).contains(&n), "counts {counts:?}");
        }
    }

    #[test]
    fn epsilon_mixes_in_the_stated_proportion() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let regions = [0, 1];
        let random = (0..10_000)
            .filter(|_| {
                choose(&regions, |_, _| Some(1.0), 0.3, &mut rng)
                    .unwrap()
                    .mode
                    == Mode::Random
            })
            .count();
        assert!((2800..=3200).contains(&random), "{random}");
        assert_eq!(choose(&[], |_, _| None, 0.3, &mut rng), None);
    }

    #[test]
    fn the_warmup_pushes_at_random_then_hands_over_to_epsilon() {
        let p = PolicyParams::default();
        assert_eq!(p.warmup, 100);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let regions = [0, 1];
        let random_share = |trials: usize, rng: &mut ChaCha8Rng| {
            (0..1000)
                .filter(|_| {
                    choose(&regions, |_, _| Some(1.0), p.epsilon_after(trials), rng)
                        .unwrap()
                        .mode
                        == Mode::Random
                })
                .count()
        };
        assert_eq!(random_share(0, &mut rng), 1000);
        assert_eq!(random_share(99, &mut rng), 1000);
        assert!((240..=360).contains(&random_share(100, &mut rng)));
        let greedy_at_once = PolicyParams { warmup: 0, ..p };
        assert_eq!(greedy_at_once.epsilon_after(0), p.epsilon);
    }
}
