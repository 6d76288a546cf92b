// The 3D view: the robot built from /api/robot (URDF primitives), posed from each
// frame's link_poses; orbit camera, grid, world axes and a target-attitude ghost.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const LINK_COLORS = {
  trunk: 0x8fa3c4,
  hip: 0x5b6781,
  thigh: 0xc9d3e3,
  calf: 0x9aa8bf,
  foot: 0x2a2f3a,
};
const HIT = new THREE.Color(0xff3b5c);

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
    for (const l of this.links) this.scene.remove(l.group);
    this.links = this.makeRobot(desc, 1);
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

  /** One robot's link groups; `opacity` < 1 draws it translucent and tinted (the second robot). */
  makeRobot(desc, opacity) {
    const second = opacity < 1;
    return desc.links.map((link) => {
      const group = new THREE.Group();
      const color = second ? new THREE.Color(0x7fe0ff) : new THREE.Color(LINK_COLORS[linkKind(link.name)]);
      const material = new THREE.MeshStandardMaterial({
        color,
        metalness: 0.25,
        roughness: 0.55,
        transparent: second,
        opacity,
        depthWrite: !second,
      });
      const geoms = link.visual.length ? link.visual : link.collision;
      for (const g of geoms) {
        const geometry = shapeGeometry(g.shape);
        if (!geometry) continue;
        const mesh = new THREE.Mesh(geometry, material);
        mesh.position.set(...g.origin.xyz);
        mesh.quaternion.copy(quat(g.origin.quat_wxyz));
        if (second) mesh.renderOrder = 2;
        group.add(mesh);
        if (second) continue;
        const edges = new THREE.LineSegments(
          new THREE.EdgesGeometry(geometry, 30),
          new THREE.LineBasicMaterial({ color: 0x0b0f17, transparent: true, opacity: 0.35 }),
        );
        edges.position.copy(mesh.position);
        edges.quaternion.copy(mesh.quaternion);
        group.add(edges);
      }
      if (link.parent === null) group.add(new THREE.AxesHelper(second ? 0.16 : 0.22));
      this.scene.add(group);
      return { name: link.name, group, material, color };
    });
  }

  /** Shows or hides the second, translucent robot (built on first use). */
  setSecond(on) {
    if (on && !this.second && this.desc) this.second = this.makeRobot(this.desc, 0.38);
    for (const l of this.second || []) l.group.visible = on;
    this.secondShown = !!(on && this.second);
  }

  /** Poses the second robot from a frame of the compared episode. */
  poseSecond(frame) {
    if (!this.secondShown || !frame) return;
    frame.link_poses.forEach((p, i) => {
      const l = this.second[i];
      if (!l) return;
      l.group.position.set(p[0], p[1], p[2]);
      l.group.quaternion.set(p[4], p[5], p[6], p[3]);
    });
  }

  /** Target attitude as the server computes it from the scenario, `[w, x, y, z]`. */
  setTarget(quatWxyz) {
    if (this.ghost) this.ghost.quaternion.copy(quat(quatWxyz));
  }

  /** Poses every link from a frame; highlights links in self-collision. */
  pose(frame) {
    const hit = new Set();
    this.highlighted = hit;
    for (const pair of frame.self_collisions || []) for (const n of pair) hit.add(n);
    frame.link_poses.forEach((p, i) => {
      const l = this.links[i];
      if (!l) return;
      l.group.position.set(p[0], p[1], p[2]);
      l.group.quaternion.set(p[4], p[5], p[6], p[3]);
      const on = hit.has(l.name);
      l.material.color.copy(on ? HIT : l.color);
      l.material.emissive.set(on ? 0x66101f : 0x000000);
    });
    const base = frame.link_poses[0];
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
