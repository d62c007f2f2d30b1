//! What gains do at hover: the loops' frequency responses and margins
//! ([`margins`]), the closed loop's eigenvalues, stability verdicts and
//! modes ([`assess`]), linear analyses both, and how hard the gyro's noise
//! works the motors ([`noise`]), which is flown.

pub mod assess;
pub mod margins;
pub mod noise;
