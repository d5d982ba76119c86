"""Offline generator of the FK golden values in tests/kinematics.rs.

Multiplies the matrices exactly as printed in the paper's equations (T_gripper, T_fixer;
Section II-D), with plain Python floats, independently of the Rust DH code. Not run by the
test suite; re-run by hand if the paper's tables change: python3 tests/golden/paper_fk.py
"""
from math import cos, pi, sin

L = 116.76


def mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def tz(d):
    return [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, d], [0, 0, 0, 1]]


def gripper(t1, t2, t3):
    a1, a2, a3, d3 = 142.0, 111.0, 200.0, 15.975
    m1 = [[cos(t1), -sin(t1), 0, a1 * cos(t1)], [sin(t1), cos(t1), 0, a1 * sin(t1)], [0, 0, 1, 0], [0, 0, 0, 1]]
    m2 = [[cos(t2), 0, -sin(t2), a2 * cos(t2)], [sin(t2), 0, cos(t2), a2 * sin(t2)], [0, -1, 0, 0], [0, 0, 0, 1]]
    m3 = [[cos(t3), -sin(t3), 0, a3 * cos(t3)], [sin(t3), cos(t3), 0, a3 * sin(t3)], [0, 0, 1, d3], [0, 0, 0, 1]]
    t = tz(L)
    for m in (m1, m2, m3):
        t = mul(t, m)
    return t


def fixer(p1, p2, p3, p4):
    a1, a2, a3, a4 = 142.0, 111.0, 80.0, 122.0
    m1 = [[cos(p1), 0, -sin(p1), a1 * cos(p1)], [sin(p1), 0, cos(p1), a1 * sin(p1)], [0, -1, 0, 0], [0, 0, 0, 1]]
    m2 = [[cos(p2), 0, sin(p2), a2 * cos(p2)], [sin(p2), 0, -cos(p2), a2 * sin(p2)], [0, 1, 0, 0], [0, 0, 0, 1]]
    m3 = [[cos(p3), 0, -sin(p3), a3 * cos(p3)], [sin(p3), 0, cos(p3), a3 * sin(p3)], [0, -1, 0, 0], [0, 0, 0, 1]]
    m4 = [[cos(p4), -sin(p4), 0, a4 * cos(p4)], [sin(p4), cos(p4), 0, a4 * sin(p4)], [0, 0, 1, 0], [0, 0, 0, 1]]
    t = tz(-L)
    for m in (m1, m2, m3, m4):
        t = mul(t, m)
    return t


def show(name, q, t):
    pos = ", ".join(f"{t[i][3]:.9f}" for i in range(3))
    rot = ", ".join(f"[{t[i][0]:.12f}, {t[i][1]:.12f}, {t[i][2]:.12f}]" for i in range(3))
    print(f"    ({name}, &{list(q)}, [{pos}], [{rot}]),")


for q in [(0.0, 0.0, 0.0), (0.3, -0.5, 0.7), (-1.2, 1.0, -0.4), (pi / 2, -0.2, 1.1)]:
    show("G", q, gripper(*q))
for q in [(0.0, 0.0, 0.0, 0.0), (0.3, -0.5, 0.7, -0.2), (-1.2, 1.0, -0.4, 0.9), (0.5, 1.3, -1.4, -1.5)]:
    show("F", q, fixer(*q))
