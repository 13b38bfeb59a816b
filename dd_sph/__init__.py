"""dd_sph: a domain-decomposed particle simulator."""
