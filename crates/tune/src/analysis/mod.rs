//! What a linear analysis says of gains at hover: the loops' frequency
//! responses and margins ([`margins`]), and the closed loop's eigenvalues,
//! stability verdicts and modes ([`assess`]).

pub mod assess;
pub mod margins;
