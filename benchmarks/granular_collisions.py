"""Granular contact laws against their analytic collisions: the table in docs/granular.md.

usage: .venv/bin/python benchmarks/granular_collisions.py

Glass-sized grains (R = 1 mm, 2500 kg/m^3). Errors are the worst over six positions of
the contact's start within a step (dt = t_c / (n + k/6), k = 0..5).
"""
import math

from dd_sph.collisions import drop, head_on
from dd_sph.models.granular import hooke_gamma_rel

RHO, R = 2500.0, 1e-3
M = RHO * 4 / 3 * math.pi * R ** 3
Y, NU = 1e7, 0.25
E_STAR = Y / (2 * (1 - NU ** 2))


def hertz_time(meff, reff, v0):
    return 2.8683 * (meff ** 2 / (reff * E_STAR ** 2 * v0)) ** 0.2


def worst(fn, tc, n):
    return max(fn(tc / (n + k / 6)) for k in range(6))


def main():
    print(f"{'case':<46} {'steps/t_c':>9} {'e error':>10} {'t_c error':>10}")
    K = 1000.0
    for e in (0.9, 0.5, 0.2):
        gamma = hooke_gamma_rel(e) * math.sqrt(0.5 * K * M)
        beta = gamma / M
        omega = math.sqrt(2 * K / M - beta ** 2)
        e_ref, tc = math.exp(-math.pi * beta / omega), math.pi / omega
        law = {"model": "hooke", "stiffness": K, "restitution": e}
        for n in (50, 100):
            de = worst(lambda dt: abs(head_on(law, 0.5, dt)[0] / e_ref - 1), tc, n)
            dt_ = worst(lambda dt: abs(head_on(law, 0.5, dt)[1] / tc - 1), tc, n)
            print(f"{f'hooke e = {e}':<46} {n:>9} {de:>10.2e} {dt_:>10.2e}")
    for v0 in (0.1, 1.0):
        tc = hertz_time(0.5 * M, 0.5 * R, v0)
        law = {"model": "hertz", "young": Y, "poisson": NU}
        for n in (20, 50):
            de = worst(lambda dt: abs(head_on(law, v0, dt)[0] - 1), tc, n)
            dt_ = worst(lambda dt: abs(head_on(law, v0, dt)[1] / tc - 1), tc, n)
            print(f"{f'hertz elastic, v0 = {v0} m/s':<46} {n:>9} {de:>10.2e} {dt_:>10.2e}")
    for e in (0.9, 0.5):
        law = {"model": "hertz", "young": Y, "poisson": NU, "restitution": e}
        dt = hertz_time(0.5 * M, 0.5 * R, 1.0) / 50
        es = [head_on(law, v0, dt)[0] for v0 in (0.1, 0.3, 1.0)]
        print(f"{f'hertz e = {e}, v0 = 0.1, 0.3, 1 m/s, one dt':<46} {'50 @1m/s':>9} "
              f"{max(abs(x / e - 1) for x in es):>10.2e}   e = {', '.join(f'{x:.5f}' for x in es)}")
    A = 2e-6
    k = 4 / 3 * E_STAR * math.sqrt(0.5 * R)
    for v0 in (0.1, 1.0):
        b = 1.5 * A * (k / (0.5 * M)) ** 0.4 * v0 ** 0.2
        series = 1 - 1.15344 * b + 0.79826 * b * b
        e = head_on({"model": "hertz", "young": Y, "poisson": NU, "dissipation": A}, v0,
                    hertz_time(0.5 * M, 0.5 * R, v0) / 100)[0]
        print(f"{f'brilliantov A = {A:g} s, v0 = {v0} m/s':<46} {100:>9} {abs(e / series - 1):>10.2e}"
              f"   e = {e:.5f}, series {series:.5f}")
    for law in ({"model": "hooke", "stiffness": 2000.0, "restitution": 0.7},
                {"model": "hertz", "young": Y, "poisson": NU, "restitution": 0.7}):
        h0 = 0.03
        v = math.sqrt(2 * 9.81 * h0)
        tc = (math.pi * math.sqrt(M / law["stiffness"]) if law["model"] == "hooke"
              else hertz_time(M, R, v))
        top = drop(law, h0, tc / 50)
        print(f"{'drop from 3 cm, ' + law['model'] + ' e = 0.7: height / (e^2 h0)':<46} {50:>9} "
              f"{abs(top / (0.49 * h0) - 1):>10.2e}")


if __name__ == "__main__":
    main()
