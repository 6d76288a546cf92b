// The 3D view: the robot built from /api/robot (URDF primitives), posed from each
// frame's link poses (its own, or forward kinematics for live frames); orbit camera,
// grid, world axes and a target-attitude ghost; in a scenario with a ground, the ground
// plane (tilted by its normal) with a rough ground's rocks on it and the links touching
// it highlighted; the trunk's path.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { posesOf } from './trajectory.js';

const LINK_COLORS = {
  trunk: 0x8fa3c4,
  hip: 0x5b6781,
  thigh: 0xc9d3e3,
  calf: 0x9aa8bf,
  foot: 0x2a2f3a,
};
const HIT = new THREE.Color(0xff3b5c);
const TOUCH = new THREE.Color(0x3ddc84);
/** Side of the square of ground drawn (m) and its grid's cells. */
const GROUND_SIDE_M = 20;
const GROUND_CELLS = 40;
/** A rock's colour: a dusty grey-brown, darker than the ground. */
const ROCK_COLOR = 0x7d7366;

function linkKind(name) {
  for (const k of ['hip', 'thigh', 'calf', 'foot']) if (name.endsWith(k)) return k;
  return 'trunk';
}

function quat([w, x, y, z]) {
  return new THREE.Quaternion(x, y, z, w);
}

/** A mesh for a URDF primitive (cylinders along their local z axis, as URDF has them). */
function shapeGeometry(shape) {
  switch (shape.type) {
    case 'box':
      return new THREE.BoxGeometry(...shape.size);
    case 'cylinder': {
      const g = new THREE.CylinderGeometry(shape.radius, shape.radius, shape.length, 28);
      g.rotateX(Math.PI / 2);
      return g;
    }
    case 'sphere':
      return new THREE.SphereGeometry(shape.radius, 20, 14);
    default:
      return null;
  }
}

export class RobotView {
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.setClearColor(0x0b0f17);
    container.appendChild(this.renderer.domElement);

    this.scene = new THREE.Scene();
    this.scene.fog = new THREE.Fog(0x0b0f17, 6, 16);
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.02, 100);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(1.1, 1.2, 0.5);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.enableDamping = true;
    this.controls.target.set(0, 0, 0);
    this.follow = true;

    this.scene.add(new THREE.HemisphereLight(0xdde8ff, 0x1a1f2a, 1.4));
    const sun = new THREE.DirectionalLight(0xffffff, 2.2);
    sun.position.set(2, -3, 4);
    this.scene.add(sun);
    const rim = new THREE.DirectionalLight(0x88aaff, 0.8);
    rim.position.set(-3, 2, -1);
    this.scene.add(rim);

    // ground-plane grid (z up) below the start, and world axes at the origin
    this.grid = new THREE.GridHelper(12, 60, 0x3a4a6a, 0x1c2538);
    this.grid.rotation.x = Math.PI / 2;
    this.grid.position.z = -2.0;
    this.scene.add(this.grid);
    const axes = new THREE.AxesHelper(0.6);
    this.scene.add(axes);

    // a scenario's ground: a translucent square with a grid, its z axis the normal
    this.ground = new THREE.Group();
    const surface = new THREE.Mesh(
      new THREE.PlaneGeometry(GROUND_SIDE_M, GROUND_SIDE_M),
      new THREE.MeshStandardMaterial({ color: 0x6e6150, roughness: 0.95, transparent: true, opacity: 0.6, side: THREE.DoubleSide, depthWrite: false }),
    );
    const groundGrid = new THREE.GridHelper(GROUND_SIDE_M, GROUND_CELLS, 0xc9b796, 0x8f806a);
    groundGrid.rotation.x = Math.PI / 2;
    groundGrid.position.z = 0.001;
    this.ground.add(surface, groundGrid);
    this.ground.visible = false;
    this.scene.add(this.ground);
    this.groundShown = false;
    // a rough ground's rocks, one instance each of a unit hemisphere standing on the
    // ground's plane (its pole on the ground's z axis, the normal), scaled to the rock
    this.rockGeometry = new THREE.SphereGeometry(1, 16, 6, 0, 2 * Math.PI, 0, Math.PI / 2).rotateX(Math.PI / 2);
    this.rockMaterial = new THREE.MeshStandardMaterial({ color: ROCK_COLOR, roughness: 1, metalness: 0, flatShading: true });
    this.rockMesh = null;
    this.rocksFrom = null;
    this.touching = new Set();

    // the trunk's path over the episode
    this.trailCount = 0;
    this.trail = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0xffa94d, transparent: true, opacity: 0.8 }));
    this.trail.frustumCulled = false;
    this.setTrailCapacity(2048);
    this.scene.add(this.trail);

    this.links = [];
    this.second = null;
    this.secondShown = false;
    this.ghost = null;
    this.renderCount = 0;
    this.resize();
    new ResizeObserver(() => this.resize()).observe(container);
  }

  resize() {
    const w = this.container.clientWidth || 1;
    const h = this.container.clientHeight || 1;
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.style.width = `${w}px`;
    this.renderer.domElement.style.height = `${h}px`;
    this.camera.aspect = w / h;
    // centre the robot in the part of the view that the HUD does not cover
    const shift = Math.min(150, w * 0.12);
    this.camera.setViewOffset(w, h, -shift, 0, w, h);
    this.camera.updateProjectionMatrix();
  }

  /** Builds the robot's links from the robot description (visual geometry, else collision). */
  build(desc) {
    this.desc = desc;
    for (const r of [this.robotA, this.robotB]) if (r) this.scene.remove(r.root);
    this.robotB = null;
    this.second = null;
    this.robotA = this.makeRobot(desc, 1);
    this.links = this.robotA.links;
    this.setSecond(false);
    // the target ghost: the trunk's outline and axes at the target attitude
    const trunk = desc.links[0];
    const g = trunk.collision[0] || trunk.visual[0];
    this.ghost = new THREE.Group();
    if (g) {
      const box = shapeGeometry(g.shape);
      const outline = new THREE.LineSegments(
        new THREE.EdgesGeometry(box),
        new THREE.LineBasicMaterial({ color: 0xffd43b }),
      );
      const fill = new THREE.Mesh(
        box,
        new THREE.MeshBasicMaterial({ color: 0xffd43b, transparent: true, opacity: 0.08, depthWrite: false }),
      );
      outline.scale.setScalar(1.08);
      fill.scale.setScalar(1.08);
      this.ghost.add(outline, fill);
    }
    const gaxes = new THREE.AxesHelper(0.3);
    gaxes.material.transparent = true;
    gaxes.material.opacity = 0.55;
    this.ghost.add(gaxes);
    this.scene.add(this.ghost);
    this.setTarget([1, 0, 0, 0]);
  }

  /**
   * One robot: `opacity` < 1 draws it translucent and tinted (the second robot). Every
   * link's shapes are instances of one BatchedMesh and the first robot's outlines one
   * line set posed here, so a robot is two draw calls rather than two per link (draw
   * calls were most of the page's script time). `links[i].group` holds link i's pose.
   */
  makeRobot(desc, opacity) {
    const second = opacity < 1;
    const root = new THREE.Group();
    const parts = desc.links.map((link) => {
      const geoms = (link.visual.length ? link.visual : link.collision)
        .map((g) => ({ geometry: shapeGeometry(g.shape), origin: g.origin }))
        .filter((g) => g.geometry);
      return { link, geoms };
    });
    const all = parts.flatMap((p) => p.geoms);
    const vertices = all.reduce((n, g) => n + g.geometry.attributes.position.count, 0);
    const indices = all.reduce((n, g) => n + (g.geometry.index ? g.geometry.index.count : 0), 0);
    const material = new THREE.MeshStandardMaterial({
      metalness: 0.25,
      roughness: 0.55,
      transparent: second,
      opacity,
      depthWrite: !second,
    });
    const batched = new THREE.BatchedMesh(all.length, vertices, indices, material);
    // the instances move every frame: no bounds to keep up to date
    batched.frustumCulled = false;
    batched.perObjectFrustumCulled = false;
    batched.sortObjects = false;
    if (second) batched.renderOrder = 2;
    root.add(batched);
    // outlines: each shape's edges in its link's frame, posed into one buffer
    const edgeLocal = [];
    const links = parts.map(({ link, geoms }) => {
      const group = new THREE.Group();
      const color = second ? new THREE.Color(0x7fe0ff) : new THREE.Color(LINK_COLORS[linkKind(link.name)]);
      const instances = geoms.map(({ geometry, origin }) => {
        const local = new THREE.Matrix4().compose(new THREE.Vector3(...origin.xyz), quat(origin.quat_wxyz), new THREE.Vector3(1, 1, 1));
        const id = batched.addInstance(batched.addGeometry(geometry));
        batched.setColorAt(id, color);
        if (!second) {
          const e = new THREE.EdgesGeometry(geometry, 30).applyMatrix4(local);
          edgeLocal.push(e.attributes.position.array);
        }
        return { id, local };
      });
      const edges = second ? null : [edgeLocal.length - geoms.length, edgeLocal.length];
      if (link.parent === null) group.add(new THREE.AxesHelper(second ? 0.16 : 0.22));
      root.add(group);
      return { name: link.name, group, instances, color, edges, shownColor: color };
    });
    let outline = null;
    if (!second) {
      const n = edgeLocal.reduce((k, a) => k + a.length, 0);
      const geometry = new THREE.BufferGeometry();
      geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(n), 3).setUsage(THREE.DynamicDrawUsage));
      outline = new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: 0x0b0f17, transparent: true, opacity: 0.35 }));
      outline.frustumCulled = false;
      root.add(outline);
    }
    this.scene.add(root);
    return { root, links, batched, outline, edgeLocal };
  }

  /**
   * Puts a robot's links at the frame's poses; `hit` names links drawn as in
   * self-collision, `touch` links drawn as on the ground (self-collision shown first).
   */
  placeRobot(robot, poses, hit = null, touch = null) {
    const m = new THREE.Matrix4();
    const out = robot.outline ? robot.outline.geometry.attributes.position : null;
    let o = 0;
    poses.forEach((p, i) => {
      const l = robot.links[i];
      if (!l) return;
      l.group.position.set(p[0], p[1], p[2]);
      l.group.quaternion.set(p[4], p[5], p[6], p[3]);
      l.group.updateMatrix();
      for (const inst of l.instances) robot.batched.setMatrixAt(inst.id, m.multiplyMatrices(l.group.matrix, inst.local));
      const c = hit && hit.has(l.name) ? HIT : touch && touch.has(l.name) ? TOUCH : l.color;
      if (c !== l.shownColor) {
        l.shownColor = c;
        for (const inst of l.instances) robot.batched.setColorAt(inst.id, c);
      }
      if (out && l.edges) {
        const e = l.group.matrix.elements;
        for (let k = l.edges[0]; k < l.edges[1]; k++) {
          const src = robot.edgeLocal[k];
          for (let j = 0; j < src.length; j += 3) {
            const x = src[j];
            const y = src[j + 1];
            const z = src[j + 2];
            out.array[o++] = e[0] * x + e[4] * y + e[8] * z + e[12];
            out.array[o++] = e[1] * x + e[5] * y + e[9] * z + e[13];
            out.array[o++] = e[2] * x + e[6] * y + e[10] * z + e[14];
          }
        }
      }
    });
    if (out) out.needsUpdate = true;
  }

  /** Shows or hides the second, translucent robot (built on first use). */
  setSecond(on) {
    if (on && !this.robotB && this.desc) {
      this.robotB = this.makeRobot(this.desc, 0.38);
      this.second = this.robotB.links;
    }
    if (this.robotB) this.robotB.root.visible = on;
    this.secondShown = !!(on && this.robotB);
  }

  /** Poses the second robot from a frame of the compared episode. */
  poseSecond(frame) {
    if (!this.secondShown || !frame) return;
    this.placeRobot(this.robotB, posesOf(this.desc, frame));
  }

  /** Target attitude as the server computes it from the scenario, `[w, x, y, z]`. */
  setTarget(quatWxyz) {
    if (this.ghost) this.ghost.quaternion.copy(quat(quatWxyz));
  }

  /**
   * The scenario's ground (`{ point, normal, rocks }`, as the server sends it, `rocks`
   * absent on a bare plane) drawn in place of the generic grid, or none (null).
   */
  setGround(plane) {
    this.groundShown = !!plane;
    this.ground.visible = this.groundShown;
    this.grid.visible = !this.groundShown;
    if (!plane) return;
    const n = new THREE.Vector3(...plane.normal).normalize();
    this.ground.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), n);
    this.ground.position.set(...plane.point);
    this.ground.updateMatrixWorld();
    this.setRocks(Array.isArray(plane.rocks) ? plane.rocks : []);
  }

  /**
   * Draws a rough ground's rocks (`{ centre, radius_m, height_m }`, the centre a world
   * point of the plane) as half-ellipsoids on the ground drawn: one instanced mesh, its
   * instances in the ground's frame. The list drawn last is kept as it is (a replay
   * sets the same ground again).
   */
  setRocks(rocks) {
    if (rocks === this.rocksFrom) return;
    this.rocksFrom = rocks;
    if (this.rockMesh) {
      this.ground.remove(this.rockMesh);
      this.rockMesh.dispose();
      this.rockMesh = null;
    }
    if (!rocks.length) return;
    const mesh = new THREE.InstancedMesh(this.rockGeometry, this.rockMaterial, rocks.length);
    const toGround = this.ground.matrixWorld.clone().invert();
    const m = new THREE.Matrix4();
    const at = new THREE.Vector3();
    const size = new THREE.Vector3();
    const upright = new THREE.Quaternion();
    rocks.forEach((r, i) => {
      at.set(...r.centre).applyMatrix4(toGround);
      size.set(r.radius_m, r.radius_m, r.height_m);
      mesh.setMatrixAt(i, m.compose(at, upright, size));
    });
    mesh.instanceMatrix.needsUpdate = true;
    mesh.computeBoundingSphere();
    this.ground.add(mesh);
    this.rockMesh = mesh;
  }

  /** The ground as drawn: its normal, a point of it and how many rocks, or null. */
  groundDrawn() {
    if (!this.groundShown) return null;
    const n = new THREE.Vector3(0, 0, 1).applyQuaternion(this.ground.quaternion);
    return { normal: n.toArray(), point: this.ground.position.toArray(), rocks: this.rockMesh ? this.rockMesh.count : 0 };
  }

  /**
   * The rocks as drawn, in world coordinates, read back from the instanced mesh: each
   * one's base centre, footprint radius, height and axis (the direction of its top).
   */
  rocksDrawn() {
    if (!this.rockMesh || !this.groundShown) return [];
    this.ground.updateMatrixWorld();
    const m = new THREE.Matrix4();
    const out = [];
    for (let i = 0; i < this.rockMesh.count; i += 1) {
      this.rockMesh.getMatrixAt(i, m);
      m.premultiply(this.ground.matrixWorld);
      const base = new THREE.Vector3(0, 0, 0).applyMatrix4(m);
      const top = new THREE.Vector3(0, 0, 1).applyMatrix4(m).sub(base);
      const rim = new THREE.Vector3(1, 0, 0).applyMatrix4(m).sub(base);
      const height = top.length();
      out.push({ centre: base.toArray(), radius_m: rim.length(), height_m: height, axis: top.divideScalar(height).toArray() });
    }
    return out;
  }

  setTrailCapacity(n) {
    const old = this.trail.geometry.attributes.position;
    const positions = new Float32Array(n * 3);
    if (old) positions.set(old.array.subarray(0, this.trailCount * 3));
    this.trail.geometry.setAttribute('position', new THREE.BufferAttribute(positions, 3).setUsage(THREE.DynamicDrawUsage));
    this.trail.geometry.setDrawRange(0, this.trailCount);
  }

  /** Empties the trunk's path. */
  resetTrail() {
    this.trailCount = 0;
    this.trail.geometry.setDrawRange(0, 0);
  }

  /** Adds a trunk position `[x, y, z]` to its path. */
  pushTrail(p) {
    const attr = this.trail.geometry.attributes.position;
    if (this.trailCount * 3 >= attr.array.length) this.setTrailCapacity(this.trailCount * 2);
    const a = this.trail.geometry.attributes.position;
    a.array.set(p, this.trailCount * 3);
    // only the new point goes to the GPU (three.js merges adjacent ranges)
    a.addUpdateRange(this.trailCount * 3, 3);
    this.trailCount += 1;
    a.needsUpdate = true;
    this.trail.geometry.setDrawRange(0, this.trailCount);
  }

  /** Poses every link from a frame; highlights links in self-collision and on the ground. */
  pose(frame) {
    const hit = new Set();
    this.highlighted = hit;
    for (const pair of frame.self_collisions || []) for (const n of pair) hit.add(n);
    this.touching = new Set(frame.ground_contacts || []);
    const poses = posesOf(this.desc, frame);
    this.placeRobot(this.robotA, poses, hit, this.touching);
    const base = poses[0];
    if (this.ghost && base) this.ghost.position.set(base[0], base[1], base[2]);
    if (this.follow && base) {
      // keep the camera's offset from the trunk while the robot falls
      const next = new THREE.Vector3(base[0], base[1], base[2]);
      const delta = next.clone().sub(this.controls.target);
      this.camera.position.add(delta);
      this.controls.target.copy(next);
    }
  }

  render() {
    this.controls.update();
    this.renderer.render(this.scene, this.camera);
    this.renderCount += 1;
  }
}
