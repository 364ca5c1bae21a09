"""The streamed OBJ reader: the same mesh whatever the chunk size, numbers bit-exact, inline comments,
``mtllib`` names with spaces, errors naming the right line across chunks, and bounded memory."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from lightnet.scene import obj_loader
from lightnet.scene.meshes import mesh_companions
from lightnet.scene.obj_loader import parse_obj, read_mtllibs, read_obj


def _reference(text: str):
    """A plain per-line reading of the OBJ subset the random files use (the format's rules, no
    speed): what the streamed reader must give."""
    v, vt, vn, tris, mats, names = [], [], [], [], [], []
    current = -1
    for raw in text.replace("\\\r\n", " ").replace("\\\n", " ").replace("\r", "").replace("\t", " ").split("\n"):
        head, _, rest = raw.strip().partition(" ")
        if head == "usemtl":
            name = rest.split(" #")[0].strip()
            if name not in names:
                names.append(name)
            current = names.index(name)
            continue
        body = rest.split("#")[0].split()
        if head == "v":
            v.append([float(x) for x in body[:3]])
        elif head == "vt":
            vt.append([float(x) for x in body[:2]] + [0.0] * (2 - len(body[:2])))
        elif head == "vn":
            vn.append([float(x) for x in body[:3]])
        elif head == "f":
            refs = []
            for ref in body:
                parts = (ref.split("/") + ["", ""])[:3]
                counts = (len(v), len(vt), len(vn))
                refs.append([-1 if not p else (int(p) - 1 if int(p) > 0 else counts[k] + int(p))
                             for k, p in enumerate(parts)])
            for j in range(1, len(refs) - 1):
                tris.append([refs[0], refs[j], refs[j + 1]])
                mats.append(current)
    t = np.array(tris, dtype=np.int64).reshape(-1, 3, 3)
    return (np.array(v).reshape(-1, 3), np.array(vt).reshape(-1, 2), np.array(vn).reshape(-1, 3),
            t[:, :, 0], t[:, :, 1], t[:, :, 2], np.array(mats, dtype=np.int32), names)


def _number(rng: random.Random) -> str:
    x = rng.uniform(-100, 100) * 10 ** rng.randint(-6, 3)
    form = rng.randrange(7)
    return [f"{x:.6f}", f"{x:.17g}", f"{x:e}", str(rng.randint(-9, 9)), f"{x:.3E}", "-0", f"{x:.12f}"][form]


def _random_obj(seed: int, lines: int = 600) -> str:
    """Vertices, uvs, normals and faces interleaved (negative and positive references in mixed
    forms, n-gons), comments inline and whole-line, blank lines, CRLF, tabs, continuations."""
    rng = random.Random(seed)
    out, nv, nvt, nvn = [], 0, 0, 0
    for _ in range(lines):
        r = rng.random()
        if r < 0.35 or nv < 3:
            out.append("v " + " ".join(_number(rng) for _ in range(3)) + rng.choice(["", " 1", " # vertex"]))
            nv += 1
        elif r < 0.45:
            out.append("vt " + " ".join(_number(rng) for _ in range(rng.choice([1, 2, 2, 3]))))
            nvt += 1
        elif r < 0.55:
            out.append("vn\t" + " ".join(_number(rng) for _ in range(3)))
            nvn += 1
        elif r < 0.6:
            out.append(rng.choice(["", "# a comment", "s off", "o part", "usemtl red # the red one",
                                   "usemtl blue", "usemtl mat#2"]))
        else:
            refs = []
            for _ in range(rng.choice([3, 3, 4, 5, 9])):
                parts = [str(rng.randint(1, nv)) if rng.random() < 0.5 else str(-rng.randint(1, nv))]
                t = (str(rng.randint(1, nvt)) if rng.random() < 0.5 else str(-rng.randint(1, nvt))) if nvt else ""
                n = (str(rng.randint(1, nvn)) if rng.random() < 0.5 else str(-rng.randint(1, nvn))) if nvn else ""
                form = rng.randrange(4)
                refs.append(parts[0] + ("" if form == 0 else f"/{t}" if form == 1 and t else
                                        f"//{n}" if form == 2 and n else f"/{t}/{n}" if t and n else ""))
            mid = rng.randrange(1, len(refs))
            cont = " \\\n " if rng.random() < 0.1 else " "
            out.append("f " + " ".join(refs[:mid]) + cont + " ".join(refs[mid:]) + rng.choice(["", " # face"]))
    ends = "\r\n" if seed % 2 else "\n"
    return ends.join(out) + ends


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("chunk", [61, 1 << 20])
def test_a_random_obj_reads_as_the_format_says_at_any_chunk_size(monkeypatch, seed, chunk):
    text = _random_obj(seed)
    monkeypatch.setattr(obj_loader, "_CHUNK", chunk)
    monkeypatch.setattr(obj_loader, "_SLOW_BYTES", 16)  # flushed often, grown for a long line
    monkeypatch.setattr(obj_loader, "_EVENTS", 2)
    m = parse_obj(text.encode())
    v, vt, vn, faces, uvi, nri, mats, names = _reference(text)
    assert len(faces) > 50
    # bit for bit: the kernel's exact decimals and np.fromstring's agree with Python's float()
    assert m.vertices.tobytes() == v.tobytes()
    assert m.uvs.tobytes() == vt.tobytes() and m.normals.tobytes() == vn.tobytes()
    np.testing.assert_array_equal(m.faces, faces)
    np.testing.assert_array_equal(m.uv_index, uvi)
    np.testing.assert_array_equal(m.normal_index, nri)
    np.testing.assert_array_equal(m.face_material, mats)
    assert m.material_names == names
    assert set(names) <= {"red", "blue", "mat#2"}  # "# the red one" was a comment, "mat#2" a name


def test_arrays_grow_past_the_first_estimate_and_keep_their_rows():
    # 8-byte vertex lines: more rows than the reader first makes room for (a vertex per 24 bytes)
    n = 20000
    text = "".join(f"v {i % 10} {i // 10 % 10} {i // 100 % 10}\n" for i in range(n))
    text += "".join(f"f {i} {i + 1} {i + 2}\n" for i in range(1, n - 1))
    m = parse_obj(text.encode())
    assert m.vertices.shape == (n, 3) and m.faces.shape == (n - 2, 3)
    np.testing.assert_array_equal(m.vertices[12345], [5, 4, 3])
    np.testing.assert_array_equal(m.faces[-1], [n - 3, n - 2, n - 1])


def test_numbers_are_bit_exact_in_every_form():
    rng = np.random.default_rng(5)
    vals = rng.standard_normal(3000) * 10.0 ** rng.integers(-30, 30, 3000)
    words = [f"{x:.17g}" if k % 4 == 0 else f"{x:.6f}" if k % 4 == 1 else f"{x:.9e}" if k % 4 == 2 else repr(float(x))
             for k, x in enumerate(vals)]
    words += ["0.1", "-0.0", "+1.5", ".5", "5.", "1e22", "1e23", "9007199254740993", "123456789012345678901",
              "0.000000000000000000000000001", "4.9e-324", "1.7976931348623157e308"]
    words += ["1"] * (-len(words) % 3)
    text = "".join(f"v {' '.join(words[i:i + 3])}\n" for i in range(0, len(words), 3)) + "f 1 2 3\n"
    got = parse_obj(text.encode()).vertices.reshape(-1)
    want = np.array([float(w) for w in words])
    assert got.tobytes() == want.tobytes()
    assert np.signbit(got[words.index("-0.0")])
    # inf and nan are numbers (where a texture coordinate holds one); a vertex must be finite
    m = parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt inf -Infinity\nvt nan 1\nf 1/1 2/2 3/1\n")
    np.testing.assert_array_equal(m.uvs, [[np.inf, -np.inf], [np.nan, 1]])
    with pytest.raises(ValueError, match="NaN or infinite vertex"):
        parse_obj(b"v 0 0 inf\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")


@pytest.mark.parametrize("line", ["v 1 0 0 # the second corner", "v 1 0 0#x", "v\t1 0 0\t#"])
def test_an_inline_comment_is_stripped(line):
    m = parse_obj(f"v 0 0 0\n{line}\nv 0 1 0\nvn 0 0 1 # up\nf 1//1 2//1 3//1 # one face\n".encode())
    np.testing.assert_array_equal(m.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m.normal_index, [[0, 0, 0]])


def test_usemtl_and_groups_lose_their_comments_but_keep_a_hash_inside_a_name():
    m = parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\ng wall # west\nusemtl brick # red\nf 1 2 3\n"
                  b"usemtl mat#2\nf 1 3 2\n")
    assert m.groups == ["wall"] and m.material_names == ["brick", "mat#2"]
    np.testing.assert_array_equal(m.face_material, [0, 1])


def test_mtllib_with_spaces_names_one_file_where_it_exists(tmp_path):
    (tmp_path / "my materials.mtl").write_text("newmtl red\nKd 1 0 0\n")
    (tmp_path / "a.mtl").write_text("newmtl a\n")
    (tmp_path / "b.mtl").write_text("newmtl b\n")
    body = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    one = tmp_path / "one.obj"
    one.write_text("mtllib my materials.mtl # the library\n" + body)
    assert read_obj(one).mtllibs == ["my materials.mtl"]
    assert read_mtllibs(one) == ["my materials.mtl"]
    assert mesh_companions(one) == [(tmp_path / "my materials.mtl").resolve()]
    two = tmp_path / "two.obj"
    two.write_text("mtllib a.mtl b.mtl\n" + body)  # no file "a.mtl b.mtl": two names, as the format says
    assert read_obj(two).mtllibs == ["a.mtl", "b.mtl"]
    assert mesh_companions(two) == [(tmp_path / "a.mtl").resolve(), (tmp_path / "b.mtl").resolve()]
    # without a folder to look in (bytes), the names are split
    assert parse_obj(("mtllib my materials.mtl\n" + body).encode()).mtllibs == ["my", "materials.mtl"]


def test_mtllib_lines_are_found_across_chunks(tmp_path, monkeypatch):
    monkeypatch.setattr(obj_loader, "_CHUNK", 64)
    p = tmp_path / "m.obj"
    p.write_text("".join(f"v {i} 0 0\n" for i in range(40)) + "mtllib first.mtl\n" + "v 0 0 1\n" * 30
                 + "  mtllib second.mtl third.mtl\nf 1 2 3\n")
    assert read_mtllibs(p) == ["first.mtl", "second.mtl", "third.mtl"]
    assert read_obj(p).mtllibs == ["first.mtl", "second.mtl", "third.mtl"]


@pytest.mark.parametrize("chunk", [50, 1 << 20])
@pytest.mark.parametrize("tail, message", [
    ("v 1 2\n", "line 304: 'v' needs 3 numbers"),
    ("f 1 2 x\n", "line 304: a face reference must be"),
    ("f 1 2\n", "line 304: a face needs at least 3 vertices"),
    ("f 1 2 -301\n", "line 304: vertex index -301 is out of range (300 read before this line, 300 in the file)"),
    ("f 1 2 301\n", "line 304: vertex index 301 is out of range (300 read before this line, 300 in the file)"),
    ("f 1/1 2/1 3/9\n", "line 304: texture coordinate index 9 is out of range (1 read before this line, 1 in"),
])
def test_an_error_names_its_physical_line_across_chunks(monkeypatch, chunk, tail, message):
    monkeypatch.setattr(obj_loader, "_CHUNK", chunk)
    # 300 vertices, one written over two lines (a continuation), then a uv, good faces and the bad line
    text = "".join(f"v {i} 0 0\n" for i in range(299)) + "v 1 \\\n 2 3\nvt 0 0\nf 1/1 2/1 3/1\n" + tail
    with pytest.raises(ValueError) as exc:
        parse_obj(text.encode())
    assert message in str(exc.value)


def test_a_line_longer_than_the_buffer_is_read(monkeypatch):
    monkeypatch.setattr(obj_loader, "_CHUNK", 64)
    n = 200
    text = "".join(f"v {np.cos(a):.17g} {np.sin(a):.17g} 0\n" for a in np.linspace(0, 2 * np.pi, n, endpoint=False))
    m = parse_obj((text + "f " + " ".join(str(i + 1) for i in range(n)) + "\n").encode())
    assert len(m.faces) == n - 2 and (m.faces[:, 0] == 0).all()
    tris = m.triangles()
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1).sum()
    assert area == pytest.approx(0.5 * n * np.sin(2 * np.pi / n), rel=1e-12)


def test_the_byte_limit_and_binary_data_are_errors(tmp_path):
    p = tmp_path / "m.obj"
    p.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match="above the 10 byte limit"):
        read_obj(p, max_bytes=10)
    assert len(read_obj(p, max_bytes=1000).faces) == 1
    with pytest.raises(ValueError, match="binary data"):
        parse_obj(b"v 0 0 0\n\0\0\0\1")


_CHILD = textwrap.dedent("""
    import json, resource, sys
    from lightnet.scene.obj_loader import parse_obj, read_obj
    parse_obj(b"v 0 0 0\\nv 1 0 0\\nv 0 1 0\\nf 1 2 3\\n")   # numba's start-up, not the read's
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    m = read_obj(sys.argv[1])
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    arrays = sum(a.nbytes for a in (m.vertices, m.faces, m.uvs, m.normals, m.uv_index, m.normal_index,
                                    m.face_material))
    print(json.dumps({"added": (peak - base) * 1024, "arrays": arrays, "triangles": len(m.faces)}))
""")


def test_a_large_obj_is_read_in_little_more_memory_than_its_arrays(tmp_path):
    # about 30 MB of v/vt/vn and f a/b/c text: read whole as Python lines it took 20x its arrays
    k = 200
    x, z = np.meshgrid(np.linspace(-1, 1, k + 1), np.linspace(-1, 1, k + 1))
    v = np.stack([x, 0.1 * np.sin(9 * x) * z, z], -1).reshape(-1, 3)
    i = np.arange((k + 1) ** 2).reshape(k + 1, k + 1) + 1
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    f = np.repeat(np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]), 3, axis=1)
    path = tmp_path / "grid.obj"
    with open(path, "w") as out:
        for _ in range(4):  # four copies of the grid, as one file
            np.savetxt(out, v, fmt="v %.6f %.6f %.6f")
            np.savetxt(out, v[:, :2], fmt="vt %.6f %.6f")
            np.savetxt(out, v, fmt="vn %.6f %.6f %.6f")
            np.savetxt(out, f - len(v) - 1, fmt="f %d/%d/%d %d/%d/%d %d/%d/%d")  # negative: this copy's
    got = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=True)
    r = json.loads(got.stdout.strip().splitlines()[-1])
    assert r["triangles"] == 4 * 2 * k * k
    size = path.stat().st_size
    assert size > 25e6 and r["arrays"] > 25e6
    # the arrays, the read buffer and page-rounding slack: not the text, not Python objects per line
    assert r["added"] <= 1.5 * r["arrays"] + 2 * obj_loader._CHUNK, (r, size)
