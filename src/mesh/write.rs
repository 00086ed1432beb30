//! Mesh files: binary little-endian PLY (positions and normals as float32, faces as uchar count +
//! int32 indices), binary STL (a facet normal per triangle from its vertices' normals; 80-byte
//! header), OBJ text (`v`, `vn`, `f a//a b//b c//c`). Written to a temporary file and renamed.
//! Hand-written: each format is a few lines, and the PLY and OBJ crates would add nothing here.

use super::Mesh;
use crate::render::write_atomic;
use anyhow::{bail, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    Ply,
    Stl,
    Obj,
}

impl MeshFormat {
    pub const ALL: [MeshFormat; 3] = [MeshFormat::Ply, MeshFormat::Stl, MeshFormat::Obj];

    /// The file name extension that names it (lower case, no dot).
    pub fn extension(self) -> &'static str {
        match self {
            MeshFormat::Ply => "ply",
            MeshFormat::Stl => "stl",
            MeshFormat::Obj => "obj",
        }
    }

    /// By the file name's extension.
    pub fn of(path: &Path) -> Result<MeshFormat> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match MeshFormat::ALL.into_iter().find(|f| f.extension() == ext) {
            Some(f) => Ok(f),
            None => bail!(
                "{}: unknown mesh format (expected .ply, .stl or .obj)",
                path.display()
            ),
        }
    }
}

fn ply(mesh: &Mesh) -> Vec<u8> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment tricast: the zero set of the field\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.positions.len(),
        mesh.triangles.len()
    );
    let mut out =
        Vec::with_capacity(header.len() + mesh.positions.len() * 24 + mesh.triangles.len() * 13);
    out.extend_from_slice(header.as_bytes());
    for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
        for v in [p.x, p.y, p.z, n.x, n.y, n.z] {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for &i in t {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    out
}

fn stl(mesh: &Mesh) -> Vec<u8> {
    let mut out = Vec::with_capacity(84 + 50 * mesh.triangles.len());
    let mut header = [0u8; 80];
    let title = b"tricast: the zero set of the field";
    header[..title.len()].copy_from_slice(title);
    out.extend_from_slice(&header);
    out.extend_from_slice(&(mesh.triangles.len() as u32).to_le_bytes());
    for t in &mesh.triangles {
        let n = t
            .iter()
            .map(|&i| mesh.normals[i as usize])
            .sum::<glam::DVec3>()
            .normalize_or_zero();
        for v in [n.x, n.y, n.z] {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
        for &i in t {
            let p = mesh.positions[i as usize];
            for v in [p.x, p.y, p.z] {
                out.extend_from_slice(&(v as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}

fn obj(mesh: &Mesh) -> Vec<u8> {
    let mut s = String::with_capacity(mesh.positions.len() * 60 + mesh.triangles.len() * 30);
    s.push_str("# tricast: the zero set of the field\n");
    for p in &mesh.positions {
        let _ = writeln!(s, "v {} {} {}", p.x as f32, p.y as f32, p.z as f32);
    }
    for n in &mesh.normals {
        let _ = writeln!(s, "vn {} {} {}", n.x as f32, n.y as f32, n.z as f32);
    }
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| i + 1);
        let _ = writeln!(s, "f {a}//{a} {b}//{b} {c}//{c}");
    }
    s.into_bytes()
}

/// Where label `value`'s mesh goes for an output named `output`: `dir/name.ext` →
/// `dir/name_VALUE.ext`.
pub fn label_mesh_path(output: &Path, value: i64) -> PathBuf {
    let stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match output.extension() {
        Some(ext) => format!("{stem}_{value}.{}", ext.to_string_lossy()),
        None => format!("{stem}_{value}"),
    };
    output.with_file_name(name)
}

/// Write `mesh` to `path` in the format its extension names.
pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<()> {
    let bytes = match MeshFormat::of(path)? {
        MeshFormat::Ply => ply(mesh),
        MeshFormat::Stl => stl(mesh),
        MeshFormat::Obj => obj(mesh),
    };
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn tetrahedron() -> Mesh {
        let positions = vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z];
        let normals = positions
            .iter()
            .map(|p| (*p - DVec3::splat(0.25)).normalize())
            .collect();
        Mesh {
            positions,
            normals,
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        }
    }

    #[test]
    fn the_three_formats() {
        let m = tetrahedron();
        assert!((m.volume() - 1.0 / 6.0).abs() < 1e-12);
        assert_eq!(m.open_or_shared_edges(), 0);
        let p = ply(&m);
        let end = b"end_header\n";
        let at = p.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let text = std::str::from_utf8(&p[..at]).unwrap();
        assert!(text.contains("element vertex 4\n") && text.contains("element face 4\n"));
        assert_eq!(p.len() - at, 4 * 24 + 4 * 13);
        assert_eq!(
            f32::from_le_bytes(p[at + 24..at + 28].try_into().unwrap()),
            1.0
        );
        let s = stl(&m);
        assert_eq!(s.len(), 84 + 4 * 50);
        assert_eq!(u32::from_le_bytes(s[80..84].try_into().unwrap()), 4);
        let o = String::from_utf8(obj(&m)).unwrap();
        assert_eq!(o.lines().filter(|l| l.starts_with("v ")).count(), 4);
        assert!(o.contains("f 1//1 3//3 2//2"));
        assert!(MeshFormat::of(Path::new("x.vtk")).is_err());
    }
}
