// (1 − e^{−z}) / z, finite and accurate down to z = 0 (mirrors
// src/fluid/rheology/bingham.rs::one_minus_exp_over_z), e^{−z} given.
fn one_minus_exp_over_z(z: real, exp_minus_z: real) -> real {
    if (z < SERIES_THRESHOLD) {
        return 1.0 - z * (0.5 - z * (1.0 / 6.0 - z * (1.0 / 24.0)));
    }
    return (1.0 - exp_minus_z) / z;
}
