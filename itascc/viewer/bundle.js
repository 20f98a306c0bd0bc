// The entry of itascc/viewer/three.bundle.min.js (three.js 0.187.0, MIT: THREE_LICENSE). To
// rebuild it, in an empty folder:
//   npm install three@0.187.0 esbuild@0.28.2
//   npx esbuild bundle.js --bundle --minify --format=iife --global-name=THREE \
//       --legal-comments=none --outfile=three.bundle.min.js
export * from "three";
export { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
export { STLLoader } from "three/examples/jsm/loaders/STLLoader.js";
export { OBJLoader } from "three/examples/jsm/loaders/OBJLoader.js";
